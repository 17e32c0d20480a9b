"""`marionette check FILE... [--clamp]`: parse and validate every file, print its diagnostics."""

from __future__ import annotations

import argparse
from pathlib import Path

from marionette_lang.commands.options import compile_limits
from marionette_lang.core.exits import Exit

NAME = "check"
HELP = "parse and validate, print diagnostics"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE")
    parser.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    compile_limits(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.tracking import RECORDINGS

    status = Exit.OK
    for path in args.files:
        diags = Diagnostics()
        program = compile_path(path, diags, clamp=args.clamp, memory_budget=args.memory_budget,
                               max_points=args.max_points, allow_outside_root=args.allow_outside_root,
                               recordings=RECORDINGS)
        diags.print()
        if program is None:
            status = Exit.INPUT_ERROR
    return status
