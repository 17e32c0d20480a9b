"""The files `marionette fmt` formats (commands/fmt.py): a folder stands for its `.mar` files, and
a changed file is rewritten atomically, keeping its mode."""

from __future__ import annotations

import os
from pathlib import Path

from marionette_lang.core.inputs import path_problem
from marionette_lang.core.outputs import write_text_atomic


def sources(paths: list[Path]) -> list[Path]:
    """The files named, with a folder standing for every `.mar` file under it (sorted)."""
    out: list[Path] = []
    for path in paths:
        if path_problem(path) is not None:  # reported when it is read, as any unreadable file
            out.append(path)
            continue
        out += sorted(p for p in path.rglob("*.mar") if p.is_file()) if path.is_dir() else [path]
    return out


def rewrite(path: Path, text: str) -> None:
    """Replace the file's text atomically, keeping its mode (and a symlink, by writing its target)."""
    target = path.resolve()
    mode = target.stat().st_mode
    write_text_atomic(target, text)
    os.chmod(target, mode & 0o7777)
