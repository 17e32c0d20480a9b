"""`marionette preview FILE [--watch]`: an interactive PyVista window with a timeline (docs/preview.md).

The window is preview.window's; this module gives it the file and how to compile it, again on
each save under --watch.
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path

from marionette_lang.commands.options import compile_limits, load_scene

NAME = "preview"
HELP = "interactive PyVista window with a timeline"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE")
    parser.add_argument("--scene", metavar="NAME")
    parser.add_argument("--clamp", action="store_true")
    parser.add_argument("--watch", action="store_true", help="recompile on save, keeping camera and frame")
    compile_limits(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.preview.window import preview  # pyvista: only here

    return preview(args.file, partial(load_scene, args), watch=args.watch)
