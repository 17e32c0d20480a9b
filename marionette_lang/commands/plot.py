"""`marionette plot FILE --scene S --figure F [--segments ...] -o curves.png|svg`: a figure's joint
angles over the scene's frames, as a graph editor shows them (graphs/; docs/plot.md).

Beside the image goes `curves.csv`, the data behind the plot (frame, then each segment's x, y, z in
degrees), so the curves can be read back exactly.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marionette_lang.commands.options import compile_limits, force, load_scene
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit

NAME = "plot"
HELP = "a figure's joint angle curves over a scene's frames, as PNG or SVG"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="OUT",
                        help="curves.png or curves.svg; the data goes beside it as curves.csv")
    parser.add_argument("--scene", metavar="NAME")
    parser.add_argument("--figure", metavar="NAME", help="default: the scene's only figure")
    parser.add_argument("--segments", nargs="+", metavar="SEGMENT",
                        help="segments to plot, in this order (commas also separate); default: those that move")
    parser.add_argument("--clamp", action="store_true")
    compile_limits(parser)
    force(parser)


def table_path(out: Path) -> Path:
    return out.with_suffix(".csv")


def run(args: argparse.Namespace) -> int:
    from marionette_lang.core.outputs import check_targets, writable_folder
    from marionette_lang.graphs.choose import choose_figure, choose_segments
    from marionette_lang.graphs.draw import FORMATS

    diags = Diagnostics()
    scene = load_scene(args, diags)
    out: Path = args.output
    ok = True
    if out.suffix.lower() not in FORMATS:
        diags.error("E077", f"cannot write `{out}`: a plot is {' or '.join(sorted(FORMATS))}, not "
                    f"`{out.suffix or '(none)'}`", None, "for example -o curves.png or -o curves.svg")
        ok = False
    ok = writable_folder(out, str(out), diags) and ok
    figure = choose_figure(scene, args.figure, diags) if scene is not None else None
    wanted = None
    if figure is not None and args.segments:
        wanted = choose_segments(figure, [s for arg in args.segments for s in arg.split(",") if s], diags)
    targets = [out, table_path(out)]
    if not ok or figure is None or diags.has_errors or not check_targets(targets, [args.file], args.force, diags):
        diags.print()
        return Exit.INPUT_ERROR
    diags.print()
    assert scene is not None
    from marionette_lang.core.outputs import write_text_atomic
    from marionette_lang.graphs.curves import angle_curves
    from marionette_lang.graphs.draw import curves_figure, curves_table, save_figure

    curves = angle_curves(scene, figure, wanted)
    save_figure(curves_figure(curves), out)
    write_text_atomic(table_path(out), curves_table(curves))
    print(f"wrote {out} and {table_path(out)} (scene {scene.name}, figure {figure.name}: "
          f"{len(curves.segments)} segment{'s' * (len(curves.segments) != 1)}, frames {scene.start}..{scene.end})",
          file=sys.stderr)
    return Exit.OK
