"""`marionette import bvh|c3d|trc FILE`: BVH motion to a class and a take, C3D or TRC markers to a
take (SPEC section 9, docs/interchange.md). The module is `import_`: `import` is a keyword.

The outputs (`OUT.mar` and its take `OUT.npz`, or the points take `OUT.npz`) are checked here
before the import reads anything: none may be FILE (`import c3d walk.npz` would replace it), and
none may be read-only without --force."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marionette_lang.commands.options import Parser, bvh_conventions, force, refused, source_and_output

NAME = "import"
HELP = "BVH to a class and take, or onto a declared one; C3D/TRC markers to a take"


def arguments(parser: argparse.ArgumentParser) -> None:
    formats = parser.add_subparsers(dest="format", required=True, parser_class=Parser)
    bvh = formats.add_parser("bvh", help="write OUT.mar (a class and a scene, or with --onto a scene of that "
                             "class) and its take OUT.npz")
    source_and_output(bvh, ".mar")
    bvh_conventions(bvh)
    bvh.add_argument("--onto", metavar="CLASS",
                     help="retarget onto a declared class: std.MODULE or FILE.mar, then :NAME for one of its "
                          "classes or species (std.human, std.human:female_50, figures.mar:robot)")
    bvh.add_argument("--species", metavar="S", help="with --onto: a species of that class (female_50)")
    bvh.add_argument("--map", metavar="MAP", help="with --onto: a name map, MAP.toml or a built-in one "
                     "(cmu, cmu-motionbuilder, mixamo; default: the first that fits the file)")
    bvh.add_argument("--ignore-limits", action="store_true",
                     help="with --onto: follow the BVH's bones even past the class's joint ranges (its fixed "
                          "axes and locks kept); the take then plays with compile --clamp, or on a class "
                          "whose ranges allow it")
    force(bvh)
    for name, what in (("c3d", "C3D"), ("trc", "TRC (OpenSim's text format)")):
        markers = formats.add_parser(name, help=f"write the markers of a {what} file as a points take OUT.npz")
        source_and_output(markers, ".npz")
        markers.add_argument("--up", choices=("z", "y"), default="z",
                             help="the lab's up axis (default z, kept as recorded)")
        force(markers)


def outputs(args: argparse.Namespace) -> list[Path]:
    """The files the import would write, or none when OUT itself is wrong (the import reports that)."""
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.interchange.bvh_import import output_path

    out = output_path(args.output, args.file, ".mar" if args.format == "bvh" else ".npz", Diagnostics())
    if out is None:
        return []
    return [out, out.with_name(f"{out.stem}.npz")] if args.format == "bvh" else [out]


def run(args: argparse.Namespace) -> int:
    from marionette_lang.core.exits import Exit

    if refused(outputs(args), [args.file], args):
        return Exit.INPUT_ERROR
    if args.format == "bvh" and (args.onto is not None or args.species is not None or args.map is not None
                                 or args.ignore_limits):
        from marionette_lang.interchange.retarget_import import import_onto

        if args.onto is None:
            print("marionette: error: --species, --map and --ignore-limits go with --onto CLASS", file=sys.stderr)
            return Exit.USAGE
        return import_onto(args.file, args.output, args.onto, species=args.species, map_file=args.map,
                           length_unit=args.length_unit, up=args.up, scale=args.scale,
                           ignore_limits=args.ignore_limits)
    if args.format == "bvh":
        from marionette_lang.interchange.bvh_import import import_bvh

        return import_bvh(args.file, args.output, length_unit=args.length_unit, up=args.up, scale=args.scale)
    if args.format == "trc":
        from marionette_lang.interchange.trc_import import import_trc

        return import_trc(args.file, args.output, up=args.up)
    from marionette_lang.interchange.c3d_import import import_c3d

    return import_c3d(args.file, args.output, up=args.up)
