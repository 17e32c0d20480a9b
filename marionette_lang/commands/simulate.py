"""`marionette simulate FILE --port URL`: film a figure with the virtual rig and send the tracker
protocol to a port; `--grid` sends the calibration grid (docs/simulate.md). The filming is
tracking.simulator.simulate's; this module compiles the scene, opens the port and paces the frames.
`--truth OUT.npz` is checked before any work (not FILE, not read-only unless --force) and written
atomically.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from marionette_lang.commands.options import force, refused
from marionette_lang.core.exits import Exit

if TYPE_CHECKING:
    from marionette_lang.core.ir import Program, Scene
    from marionette_lang.tracking.simulator.simulate import Truth

NAME = "simulate"
HELP = "film a figure with the virtual rig and send the tracker protocol"


def _rate(text: str) -> float:
    value = float(text.lower().removesuffix("hz"))
    if not value > 0:
        raise argparse.ArgumentTypeError(f"rate {text} must be positive")
    return value


def _percent(text: str) -> float:
    value = float(text[:-1]) / 100 if text.endswith("%") else float(text)
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"dropout {text} must be 0..100%")
    return value


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE", nargs="?")
    parser.add_argument("--scene", metavar="NAME")
    parser.add_argument("--figure", metavar="NAME")
    parser.add_argument("--tracker", metavar="[FIGURE=]NAME", action="append",
                        help="wear this tracker's garment: its LED groups and ids (default: the built-in garment, "
                        "docs/simulate.md); FIGURE=NAME, once per figure, films several performers at once")
    parser.add_argument("--port", required=True, metavar="URL",
                        help="pyserial URL: a device path, socket://, loop://")
    parser.add_argument("--rate", type=_rate, default=120.0, metavar="HZ", help="frames a second (default 120Hz)")
    parser.add_argument("--noise", type=float, default=0.5, metavar="UNITS", help="sensor noise sigma (default 0.5)")
    parser.add_argument("--occlusion", action="store_true", help="hide LEDs behind the body")
    parser.add_argument("--dropout", type=_percent, default=0.0, metavar="P", help="random sample loss, e.g. 1%%")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--truth", type=Path, metavar="OUT.npz", help="write what was filmed (docs/simulate.md)")
    parser.add_argument("--grid", action="store_true", help="send the calibration grid instead of a figure")
    parser.add_argument("--cycles", type=int, default=10, help="grid passes to send (default 10)")
    parser.add_argument("--fast", action="store_true", help="write everything at once, without real-time pacing")
    parser.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    force(parser)


def _performers(args: argparse.Namespace, program: Program, scene: Scene,
                trackers: list[str]) -> tuple[bytes, dict[str, Truth]]:
    """`--tracker FIGURE=NAME` for each performer: every figure filmed at once, each in its garment
    (tracking.simulator.performers); ValueError for a malformed option or a figure named twice."""
    from marionette_lang.tracking.simulator.performers import simulate_performers
    from marionette_lang.tracking.simulator.simulate import pick_figure, tracker_garment

    if args.figure is not None:
        raise ValueError("with several performers, name each figure in its `--tracker FIGURE=NAME`, not --figure")
    cast, names = [], []
    for option in trackers:
        figure, _, name = option.partition("=")
        if not figure or not name:
            raise ValueError(f"--tracker {option}: with several performers, write FIGURE=TRACKER for each")
        if figure in names:
            raise ValueError(f"figure `{figure}` is given two --tracker options")
        names.append(figure)
        cast.append((pick_figure(scene, figure), tracker_garment(program, scene, figure, name)))
    data, truths = simulate_performers(scene, cast, args.rate, args.noise, args.occlusion, args.dropout, args.seed)
    return data, dict(zip(names, truths, strict=True))


def truth_path(given: Path) -> Path:
    """Where `--truth` writes: numpy's own rule, `.npz` added to a name without it."""
    return given if given.suffix == ".npz" else given.with_name(f"{given.name}.npz")


def run(args: argparse.Namespace) -> int:
    """Build the stream, write the truth, then send it; 0 on success, 1 on input errors, 2 on port errors."""
    import serial

    from marionette_lang.core.outputs import write_atomic
    from marionette_lang.tracking.simulator.simulate import grid_frames, simulate_frames, tracker_garment, write_paced
    from marionette_lang.tracking.wire.protocol import BAUD

    truth_out = None if args.truth is None else truth_path(args.truth)
    if truth_out is not None and refused([truth_out], [] if args.file is None else [args.file], args):
        return Exit.INPUT_ERROR
    if args.grid:
        data, truth = grid_frames(args.rate, args.noise, args.dropout, args.seed, args.cycles)
        truths = {"": truth}
    else:
        from marionette_lang.compiler import load_program
        from marionette_lang.core.diagnostics import Diagnostics
        from marionette_lang.tracking import RECORDINGS

        if args.file is None:
            print("error: simulate needs FILE (or --grid)")
            return Exit.INPUT_ERROR
        diags = Diagnostics()
        loaded = load_program(args.file, diags, scene=args.scene, clamp=args.clamp, recordings=RECORDINGS)
        diags.print()
        if loaded is None:
            return Exit.INPUT_ERROR
        program, scene = loaded
        trackers = args.tracker or []
        try:
            if len(trackers) > 1 or any("=" in t for t in trackers):
                data, truths = _performers(args, program, scene, trackers)
            else:
                wear = tracker_garment(program, scene, args.figure, trackers[0]) if trackers else None
                data, truth = simulate_frames(scene, args.figure, args.rate, args.noise, args.occlusion,
                                              args.dropout, args.seed, wear=wear)
                truths = {"": truth}
        except ValueError as exc:
            print(f"error: {exc}")
            return Exit.INPUT_ERROR
    if truth_out is not None:
        for name, one in truths.items():  # several performers: OUT.FIGURE.npz each
            write_atomic(truth_out.with_name(f"{truth_out.stem}.{name}.npz") if name else truth_out, one.save)
    try:
        port = serial.serial_for_url(args.port, baudrate=BAUD)
    except (serial.SerialException, ValueError) as exc:
        print(f"error: cannot open {args.port}: {exc}")
        return Exit.USAGE
    with port:
        write_paced(port, data, args.rate, pace=not args.fast)
    return Exit.OK
