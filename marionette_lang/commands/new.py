"""`marionette new NAME [--in PARENT] [--force]`: a project scaffold in PARENT/NAME (docs/new.md);
the files and how they are written are scaffold's. An empty PARENT/NAME that is read-only is
refused (E061) unless --force."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marionette_lang.commands.options import force, refused
from marionette_lang.core.exits import Exit
from marionette_lang.scaffold import DRIVER, ScaffoldError, create, project_name

NAME = "new"
HELP = "create a project scaffold in ./NAME (docs/new.md)"


def _name(text: str) -> str:
    """NAME as argparse checks it: a bad one is a usage error (exit 2), with scaffold's message."""
    try:
        return project_name(text)
    except ScaffoldError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", type=_name, metavar="NAME", help="the project's folder and name, e.g. my-show")
    parser.add_argument("--in", dest="parent", type=Path, default=Path("."), metavar="PARENT",
                        help="create PARENT/NAME instead of ./NAME (PARENT must exist)")
    force(parser)


def run(args: argparse.Namespace) -> int:
    target: Path = args.parent / args.name
    if refused([target], [], args, folders=False):  # scaffold says what is wrong with PARENT
        return Exit.INPUT_ERROR
    try:
        files = create(target, args.name)
    except ScaffoldError as exc:
        print(f"marionette: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    print(f"created {target}: {', '.join(files)}")
    print(f"semantic diffs in git: run `{DRIVER}` once in the repository (README.md)")
    return Exit.OK
