"""`marionette export bvh FILE`: one figure of a compiled scene as BVH, in world space
(SPEC section 9, docs/interchange.md)."""

from __future__ import annotations

import argparse
from functools import partial

from marionette_lang.commands.options import (
    Parser,
    bvh_conventions,
    compile_limits,
    force,
    load_scene,
    source_and_output,
)

NAME = "export"
HELP = "a compiled figure's motion as BVH"


def arguments(parser: argparse.ArgumentParser) -> None:
    bvh = parser.add_subparsers(dest="format", required=True, parser_class=Parser).add_parser(
        "bvh", help="write one figure of a scene as OUT.bvh")
    source_and_output(bvh, ".bvh")
    bvh_conventions(bvh)
    bvh.add_argument("--scene", metavar="NAME", help="the scene to export when the file has several")
    bvh.add_argument("--figure", metavar="NAME", help="the figure to export when the scene has several")
    bvh.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    compile_limits(bvh)
    force(bvh)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.interchange.bvh_export import export_bvh

    return export_bvh(args.file, partial(load_scene, args), args.output, figure=args.figure,
                      length_unit=args.length_unit, up=args.up, scale=args.scale, force=args.force)
