"""`marionette render FILE -o 'out/frame.####.png'`: offscreen frames through OpenImageIO (docs/render.md).

The work, and the checks of the options against the scene, are preview.render's; this module adds
the check of the images it would write (`core.outputs.check_targets`: none may be FILE, none may
be read-only without --force) before any is drawn.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path

from marionette_lang.commands.options import compile_limits, farm, force, load_scene, on_farm
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit

NAME = "render"
HELP = "offscreen frames through OpenImageIO"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE")
    parser.add_argument("-o", "--output", required=True, metavar="OUT",
                        help="an image path; #### is replaced by the zero-padded frame number")
    parser.add_argument("--scene", metavar="NAME")
    parser.add_argument("--clamp", action="store_true")
    parser.add_argument("--frames", metavar="A..B", help="default: the scene's frames")
    parser.add_argument("--size", metavar="WxH", default="640x480")
    parser.add_argument("--style", choices=("stick", "cloud", "axes"), help="default: each figure's own style")
    parser.add_argument("--camera", metavar="NAME",
                        help="default: the scene's first camera; `all`: every camera, tiled in one image")
    parser.add_argument("--traces", action="store_true", help="draw joint trajectories over the frames")
    parser.add_argument("--sheet", type=int, metavar="N", help="write one contact sheet of N frames")
    compile_limits(parser)
    force(parser)
    farm(parser)


def run(args: argparse.Namespace) -> int:
    """What `preview.render.render` does, with the images checked between the plan and the drawing."""
    from marionette_lang.core.outputs import check_targets
    from marionette_lang.preview.render import RenderOptions, execute, plan

    if on_farm(args) and args.sheet is not None:
        print("marionette: error: --sheet is one image; --workers and --cluster share out the frames of a "
              "sequence", file=sys.stderr)
        return Exit.USAGE
    diags = Diagnostics()
    options = RenderOptions(args.output, size=args.size, frames=args.frames, style=args.style,
                            camera=args.camera, traces=args.traces, sheet=args.sheet)
    with _inputs(args) as inputs:  # the files the compile reads: a farm's frames depend on them
        scene = load_scene(args, diags)
    checked = plan(scene, options, diags)
    if checked is not None:
        out = checked.output
        targets = [out.path] if checked.sheet is not None else [out.for_frame(f) for f in checked.frames]
        if not check_targets(targets, [args.file], args.force, diags):
            checked = None
    diags.print()
    if checked is None:
        return Exit.INPUT_ERROR
    if on_farm(args):
        from marionette_lang.commands.options import farm_where
        from marionette_lang.farm.jobs.render import render_on_farm

        limits = (args.clamp, args.memory_budget, args.max_points, args.allow_outside_root)
        return render_on_farm(checked, args.file, options, limits, inputs, farm_where(args))
    return execute(checked)


def _inputs(args: argparse.Namespace) -> contextlib.AbstractContextManager[set[Path]]:
    """Record the files opened meanwhile on a farm (core.inputs.recorded_inputs); else nothing."""
    if not on_farm(args):
        return contextlib.nullcontext(set())
    from marionette_lang.core.inputs import recorded_inputs

    return recorded_inputs()
