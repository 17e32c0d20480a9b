"""The report's folder: what counts as an earlier report, and replacing one whole.

A report is many files, so it is built in a hidden folder beside DIR (`.DIR.PID.XXXXXXXX.tmp`,
named as core.outputs names temporary files) and renamed into place once complete. A folder
cannot be renamed over a non-empty one, so an earlier report is first renamed aside
(`.DIR.PID.old.tmp`) and removed after: a run killed between the two renames leaves the old
report under that name, never half of either.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from marionette_lang.core.outputs import stale_temporaries, temp_prefix

MARK = '<meta name="generator" content="marionette solve --report">'
INDEX = "index.html"
SUFFIXES = (".png", ".html")


def is_report(folder: Path) -> bool:
    """Whether `folder` holds an earlier report and nothing else: an index.html with MARK and only
    regular .png and .html files beside it. Replacing it loses nothing the user made."""
    try:
        entries = list(os.scandir(folder))
        with open(folder / INDEX, encoding="utf-8", errors="replace") as handle:
            head = handle.read(4096)
    except OSError:
        return False
    return MARK in head and all(e.is_file(follow_symlinks=False) and e.name.endswith(SUFFIXES) for e in entries)


def problem(folder: Path, inputs: list[Path], force: bool) -> str | None:
    """Why `folder` may not be written, or None. A folder holding one of `inputs` (the take, the
    source, the angles take) is refused even with `force`, since replacing it would delete them;
    anything else already there that is not an empty folder or an earlier report, unless `force`."""
    where = folder.resolve()
    for path in inputs:
        if path.resolve().is_relative_to(where):
            return f"it holds `{path}`, which replacing it would delete (--force does not allow this)"
    if force or not os.path.lexists(folder):
        return None
    if folder.is_dir() and not folder.is_symlink() and (is_report(folder) or not any(os.scandir(folder))):
        return None
    return "it exists and is not an earlier report: name a new folder, or pass --force to replace it"


def remove_stale(folder: Path) -> None:
    """Remove the build and aside folders of earlier runs on `folder` that were killed outright."""
    for path in stale_temporaries([folder], directories=True):
        shutil.rmtree(path, ignore_errors=True)


def write_folder(folder: Path, build: Callable[[Path], None]) -> None:
    """`build` into a new hidden folder beside `folder`, then put it in `folder`'s place; on any
    failure or interrupt the temporary folder goes and `folder` is as it was."""
    remove_stale(folder)
    parent = folder.parent if str(folder.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(folder), suffix=".tmp", dir=parent))
    aside = parent / f"{temp_prefix(folder)}old.tmp"
    try:
        build(tmp)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes it private to its owner
        if os.path.lexists(folder):
            os.rename(folder, aside)
        os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if os.path.lexists(aside) and not os.path.lexists(folder):
            os.rename(aside, folder)
        raise
    shutil.rmtree(aside, ignore_errors=True)
