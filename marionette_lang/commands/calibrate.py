"""`marionette calibrate GRID_TAKE -o rig.json`: a recorded pass of the calibration grid to a rig.

The grid is the rig's fixed board of known lights (`calibrate.grid_lights`, docs/calibration.md).
A light too many for one frame's 128 ids travels in batches: light i is id i % 128 of the frame
whose number is i // 128 modulo the batch count, as `simulate --grid` sends it. Every pass in the
take is averaged, then each camera is calibrated and the report printed. The rig's path is checked
before any work: not GRID_TAKE, and not read-only unless --force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from marionette_lang.commands.options import force, refused
from marionette_lang.core.exits import Exit
from marionette_lang.tracking.optics.camera import dequantize, save_rig
from marionette_lang.tracking.wire.mtake import MtakeError, read_mtake
from marionette_lang.tracking.wire.protocol import MAX_SAMPLES

NAME = "calibrate"
HELP = "a recorded pass of the calibration grid to rig.json"


def grid_observations(codes: np.ndarray, numbers: np.ndarray, lights: int) -> np.ndarray:
    """(F, C, 128, 2) codes of grid frames -> (C, passes, lights, 2) sensor units, NaN where unseen."""
    batches = -(-lights // MAX_SAMPLES)
    batch = numbers % batches
    passes = int(np.bincount(batch, minlength=batches).max()) if len(numbers) else 0
    out = np.full((codes.shape[1], max(passes, 1), batches * MAX_SAMPLES, 2), np.nan)
    seen = np.zeros(batches, dtype=np.int64)
    for f, b in enumerate(batch.tolist()):  # one frame per batch and pass: tens of frames, not a hot path
        out[:, seen[b], b * MAX_SAMPLES:(b + 1) * MAX_SAMPLES] = dequantize(codes[f])
        seen[b] += 1
    return out[:, :, :lights]


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("take", type=Path, metavar="GRID_TAKE",
                        help="a .mtake of the grid (record while simulate --grid)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="rig.json")
    force(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.tracking.optics.calibrate import CalibrationError, calibrate, grid_lights  # scipy: only here

    if refused([args.output], [args.take], args):
        return Exit.INPUT_ERROR
    try:
        contents = read_mtake(args.take)
    except (OSError, MtakeError) as exc:
        print(f"{args.take}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    frames = contents.frames
    if not len(frames):
        print(f"{args.take}: error: the take holds no frames", file=sys.stderr)
        return Exit.INPUT_ERROR
    lights = grid_lights()
    observed = grid_observations(frames.codes(), frames.number, len(lights))
    names = [f"cam{c}" for c in range(observed.shape[0])]
    if observed.shape[0] == 2:
        names = ["left", "right"]  # the default rig's two cameras
    try:
        rig, report = calibrate(lights, list(observed), names)
    except CalibrationError as exc:
        print(f"{args.take}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    if args.output.suffix != ".json":
        print(f"{args.output}: error: a rig is written as .json", file=sys.stderr)
        return Exit.INPUT_ERROR
    save_rig(args.output, rig)
    print(report.text())
    print(f"wrote {args.output} ({len(rig.cameras)} cameras, {len(frames)} frames of {len(lights)} grid lights)")
    return Exit.OK
