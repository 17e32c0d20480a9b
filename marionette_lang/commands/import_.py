"""`marionette import bvh|usd|c3d|trc FILE`: BVH motion or a UsdSkel skeleton's animation to a class and a
take, C3D or TRC markers to a take (SPEC section 9, docs/interchange.md). The module is `import_`: `import`
is a keyword.

The outputs (`OUT.mar` and its take `OUT.npz`, or the points take `OUT.npz`) are checked here
before the import reads anything: none may be FILE (`import c3d walk.npz` would replace it), and
none may be read-only without --force."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marionette_lang.commands.options import Parser, bvh_conventions, force, refused, source_and_output

NAME = "import"
HELP = "BVH or USD skeleton to a class and take, or onto a declared one; C3D/TRC to a take"


def arguments(parser: argparse.ArgumentParser) -> None:
    formats = parser.add_subparsers(dest="format", required=True, parser_class=Parser)
    bvh = formats.add_parser("bvh", help="write OUT.mar (a class and a scene, or with --onto a scene of that "
                             "class) and its take OUT.npz")
    source_and_output(bvh, ".mar")
    bvh_conventions(bvh)
    retarget_options(bvh, "BVH")
    force(bvh)
    usd = formats.add_parser("usd", help="write OUT.mar (a class and a scene, or with --onto a scene of that class) "
                             "and its take OUT.npz from a UsdSkel skeleton and its animation")
    source_and_output(usd, ".mar")
    usd.add_argument("--skeleton", metavar="PATH",
                     help="the Skeleton prim to import when the stage has several (its path, or its name)")
    retarget_options(usd, "USD")
    force(usd)
    for name, what in (("c3d", "C3D"), ("trc", "TRC (OpenSim's text format)")):
        markers = formats.add_parser(name, help=f"write the markers of a {what} file as a points take OUT.npz")
        source_and_output(markers, ".npz")
        markers.add_argument("--up", choices=("z", "y"), default="z",
                             help="the lab's up axis (default z, kept as recorded)")
        force(markers)


def retarget_options(parser: argparse.ArgumentParser, kind: str) -> None:
    """--onto and what goes with it, for `import bvh` and `import usd` alike."""
    parser.add_argument("--onto", metavar="CLASS",
                        help="retarget onto a declared class: std.MODULE or FILE.mar, then :NAME for one of its "
                             "classes or species (std.human, std.human:female_50, figures.mar:robot)")
    parser.add_argument("--species", metavar="S", help="with --onto: a species of that class (female_50)")
    parser.add_argument("--map", metavar="MAP", help="with --onto: a name map, MAP.toml or a built-in one "
                        "(cmu, cmu-motionbuilder, mixamo; default: the first that fits the file)")
    parser.add_argument("--ignore-limits", action="store_true",
                        help=f"with --onto: follow the {kind}'s bones even past the class's joint ranges (its fixed "
                             "axes and locks kept); the take then plays with compile --clamp, or on a class "
                             "whose ranges allow it")


def outputs(args: argparse.Namespace) -> list[Path]:
    """The files the import would write, or none when OUT itself is wrong (the import reports that)."""
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.interchange.bvh_import import output_path

    classes = args.format in ("bvh", "usd")
    out = output_path(args.output, args.file, ".mar" if classes else ".npz", Diagnostics())
    if out is None:
        return []
    return [out, out.with_name(f"{out.stem}.npz")] if classes else [out]


def run(args: argparse.Namespace) -> int:
    from marionette_lang.core.exits import Exit

    if refused(outputs(args), [args.file], args):
        return Exit.INPUT_ERROR
    if args.format in ("bvh", "usd") and args.onto is None and (args.species is not None or args.map is not None
                                                                 or args.ignore_limits):
        print("marionette: error: --species, --map and --ignore-limits go with --onto CLASS", file=sys.stderr)
        return Exit.USAGE
    if args.format == "usd":
        from marionette_lang.interchange.usd_import import import_usd

        return import_usd(args.file, args.output, skeleton=args.skeleton, onto=args.onto, species=args.species,
                          map_file=args.map, ignore_limits=args.ignore_limits)
    if args.format == "bvh" and args.onto is not None:
        from marionette_lang.interchange.retarget_import import import_onto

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
