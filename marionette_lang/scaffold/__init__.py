"""A project scaffold in PARENT/NAME, for `marionette new NAME [--in PARENT]` (issue 6, docs/new.md;
the command is commands/new.py).

The files come from `templates/` (package data), with `{{name}}` replaced. They are written into
a hidden temporary folder beside the target, which is then renamed into place: a failed run
leaves nothing behind, and a concurrent writer never sees half a project.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

from marionette_lang.core.outputs import write_text_atomic

TEMPLATES = Path(__file__).resolve().parent / "templates"
# template -> path in the project (dot files are stored without their dot: package data globs skip them).
# `out/.gitkeep` (empty) keeps the output folder in git, whose .gitignore ignores only what is in it.
FILES = {"marionette.toml": "marionette.toml", "scenes/main.mar": "scenes/main.mar", "README.md": "README.md",
         "gitattributes": ".gitattributes", "gitignore": ".gitignore", "out/gitkeep": "out/.gitkeep"}
NAME = re.compile(r"[a-z][a-z0-9]*(?:[-_][a-z0-9]+)*")
MAX_NAME = 64
DRIVER = 'git config diff.marionette.command "marionette diff --git"'


class ScaffoldError(Exception):
    """A project that cannot be created; the message is one line for the user."""


def project_name(text: str) -> str:
    """NAME: lowercase ASCII letters and digits, single `-` or `_` between them, starting with a letter;
    ScaffoldError otherwise."""
    if len(text) <= MAX_NAME and NAME.fullmatch(text):
        return text
    suggestion = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    hint = f" (e.g. `{suggestion}`)" if NAME.fullmatch(suggestion) and len(suggestion) <= MAX_NAME else ""
    raise ScaffoldError(
        f"`{text}` is not a project name: use lowercase letters and digits, with single `-` or `_` between them, "
        f"starting with a letter, at most {MAX_NAME} characters{hint}")


def render(name: str) -> dict[str, str]:
    """The project's files, path -> text."""
    return {dest: (TEMPLATES / src).read_text(encoding="utf-8").replace("{{name}}", name)
            for src, dest in FILES.items()}


def create(target: Path, name: str) -> list[str]:
    """Write the scaffold to `target` (absent or an empty folder); the files written, in order."""
    try:
        full = target.is_dir() and any(target.iterdir())
    except OSError as exc:
        raise ScaffoldError(f"cannot read `{target}`: {exc.strerror or exc}") from None
    if full:
        raise ScaffoldError(f"`{target}` already exists and is not empty; pick another NAME or empty it")
    if target.exists() and not target.is_dir():
        raise ScaffoldError(f"`{target}` already exists and is not a folder")
    parent = target.parent
    if not parent.is_dir():
        raise ScaffoldError(f"cannot create `{target}`: `{parent}` is not a folder")
    mask = os.umask(0)
    os.umask(mask)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".new", dir=parent))
    except OSError as exc:
        raise ScaffoldError(f"cannot create `{target}`: {exc.strerror or exc}") from None
    try:
        files = render(name)
        for rel, text in files.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(tmp / rel, text)
        for folder in (tmp, *(p for p in tmp.rglob("*") if p.is_dir())):
            os.chmod(folder, 0o777 & ~mask)  # mkdtemp makes the folder private to its owner
        os.replace(tmp, target)  # onto an empty folder too; fails if one appeared and filled meanwhile
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise ScaffoldError(f"cannot create `{target}`: {exc.strerror or exc}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return list(files)
