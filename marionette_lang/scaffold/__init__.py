"""`marionette new NAME [--in PARENT]`: a project scaffold in PARENT/NAME (issue 6, docs/new.md).

The files come from `templates/` (package data), with `{{name}}` replaced. They are written into
a hidden temporary folder beside the target, which is then renamed into place: a failed run
leaves nothing behind, and a concurrent writer never sees half a project.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

from marionette_lang.core.outputs import write_text_atomic

OK, INPUT_ERROR = 0, 1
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
    """NAME: lowercase ASCII letters and digits, single `-` or `_` between them, starting with a letter."""
    if len(text) <= MAX_NAME and NAME.fullmatch(text):
        return text
    suggestion = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    hint = f" (e.g. `{suggestion}`)" if NAME.fullmatch(suggestion) and len(suggestion) <= MAX_NAME else ""
    raise argparse.ArgumentTypeError(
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


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("new", help="create a project scaffold in ./NAME (docs/new.md)")
    p.add_argument("name", type=project_name, metavar="NAME", help="the project's folder and name, e.g. my-show")
    p.add_argument("--in", dest="parent", type=Path, default=Path("."), metavar="PARENT",
                   help="create PARENT/NAME instead of ./NAME (PARENT must exist)")


def run(args: argparse.Namespace) -> int:
    target: Path = args.parent / args.name
    try:
        files = create(target, args.name)
    except ScaffoldError as exc:
        print(f"marionette: error: {exc}", file=sys.stderr)
        return INPUT_ERROR
    print(f"created {target}: {', '.join(files)}")
    print(f"semantic diffs in git: run `{DRIVER}` once in the repository (README.md)")
    return OK
