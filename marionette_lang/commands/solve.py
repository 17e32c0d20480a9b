"""`marionette solve TAKE.mtake --tracker NAME FILE -o take.npz`: a recorded take to joint angles.

FILE declares the tracker (and the class it is for); the take is run through the offline
pipeline (tracking.pipeline) and written as an angles take (docs/takes.md) at the take's own
rate, which any scene can then `take "take.npz"`, resampled to its fps. OUT is checked before any
work: not TAKE or FILE, and not read-only unless --force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marionette_lang.commands.options import force, refused
from marionette_lang.core.exits import Exit

NAME = "solve"
HELP = "a recorded .mtake through the tracker's pipeline to an angles take"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("take", type=Path, metavar="TAKE.mtake")
    parser.add_argument("--tracker", required=True, metavar="NAME", help="the tracker declared in FILE")
    parser.add_argument("file", type=Path, metavar="FILE", help="the source file declaring the tracker")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.npz")
    parser.add_argument("--clamp", action="store_true", help=argparse.SUPPRESS)
    force(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.core.take import Take, save_take
    from marionette_lang.tracking import RECORDINGS
    from marionette_lang.tracking.solving.pipeline import PipelineError, named_tracker, process_take

    if args.output.suffix != ".npz" or not args.output.parent.is_dir():
        print(f"{args.output}: error: name a .npz file in an existing folder", file=sys.stderr)
        return Exit.INPUT_ERROR
    if refused([args.output], [args.take, args.file], args):
        return Exit.INPUT_ERROR
    diags = Diagnostics()
    program = compile_path(args.file, diags, recordings=RECORDINGS)
    diags.print()
    if program is None:
        return Exit.INPUT_ERROR
    try:
        tracker, body = named_tracker(program, args.tracker)
    except PipelineError as exc:
        print(f"{args.file}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    try:
        out = process_take(args.take, tracker, body)
    except PipelineError as exc:
        print(f"{args.take}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    for text in out.warnings:
        print(f"{args.take}: warning: {text}", file=sys.stderr)
    save_take(args.output, Take("angles", out.rate, body.names, body.class_name, out.angles, out.root_at,
                                source=f"marionette solve {Path(args.take).name} --tracker {tracker.name}",
                                meta={"lost_frames": str(out.lost), "seen": f"{out.seen:.3f}"}))
    print(f"wrote {args.output}: {len(out.angles)} frames at {out.rate:g} Hz, {out.lost} lost frames filled, "
          f"{out.seen:.0%} of group samples seen", file=sys.stderr)
    return Exit.OK
