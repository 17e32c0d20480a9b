"""`marionette record`: its arguments, and running the recorder (`record.record`) with, for `--scene`,
the live solve (`live_take.LiveTake`) and, for `--preview`, its window (`live_preview.LiveFigure`).
docs/recording.md is the user's account."""

from __future__ import annotations

import argparse
import contextlib
import gc
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from marionette_lang.core.exits import Exit
from marionette_lang.tracking.wire.protocol import BAUD
from marionette_lang.tracking.wire.record import RecordError, RecordSummary, record

NAME = "record"
HELP = "record the tracker's stream from a serial port to a .mtake take"


def arguments(p: argparse.ArgumentParser) -> None:
    """`marionette record --port URL --tracker NAME FILE --out take.mtake [--scene S] [--preview]`."""
    p.add_argument("file", type=Path, metavar="FILE", help="the scene file the take is for (stored in the header)")
    p.add_argument("--port", required=True, metavar="URL",
                   help="a device (/dev/ttyUSB0) or any pyserial URL (socket://host:port, rfc2217://...)")
    p.add_argument("--tracker", required=True, metavar="NAME", action="append",
                   help="the tracker's name, stored in the header; once per garment when several performers share "
                        "the stream (with --scene, the first is solved live)")
    p.add_argument("--out", "-o", required=True, type=Path, metavar="TAKE.mtake")
    p.add_argument("--baud", type=int, default=BAUD, help=f"line rate (default {BAUD})")
    p.add_argument("--no-reconnect", dest="reconnect", action="store_false",
                   help="stop when the port goes away instead of waiting for it")
    p.add_argument("--scene", metavar="NAME",
                   help="solve the stream live onto this scene's figure of the tracker's class (docs/recording.md)")
    p.add_argument("--figure", metavar="NAME", help="with --scene: the figure performed (default: the scene's "
                   "first figure of the tracker's class)")
    p.add_argument("--preview", action="store_true",
                   help="with --scene: show the performed figure in a window while the scene's others play")


def run(args: argparse.Namespace) -> int:
    """Exit 0 when the take was recorded; 1 when it could not start (port, output, or with --scene
    the scene, tracker, figure or rig) or no valid frame ever came (wrong port, baud or protocol
    version); 2 for wrong usage, or --preview with no display."""
    if (args.preview or args.figure is not None) and args.scene is None:
        print("marionette record: error: --preview and --figure need --scene NAME", file=sys.stderr)
        return Exit.USAGE
    if not args.file.is_file():
        print(f"marionette record: error: the scene file `{args.file}` does not exist", file=sys.stderr)
        return Exit.INPUT_ERROR
    if args.out.suffix != ".mtake" or not args.out.parent.is_dir():
        print(f"marionette record: error: cannot write `{args.out}`: name a .mtake file in an existing folder",
              file=sys.stderr)
        return Exit.INPUT_ERROR
    header: dict[str, Any] = {"scene_file": str(args.file)}
    live = _live(args) if args.scene is not None else (None, None, None)
    if isinstance(live, int):
        return live
    take, figure, scene = live
    window = None
    if take is not None:
        header.update(scene=scene.name, figure=figure.name)
        window = _window(figure, scene) if args.preview else None
        if isinstance(window, int):
            return window
    stop = threading.Event()

    def recording() -> RecordSummary:
        return record(args.port, args.out, " ".join(args.tracker), baud=args.baud, reconnect=args.reconnect, stop=stop,
                      header=header, on_frames=None if take is None else take.feed, live=take)

    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    # Everything made so far (modules, the compiled scene, the solver, a preview's VTK objects) lives as
    # long as the take: frozen, the collector's passes during it skip them. Unfrozen, one full pass
    # over them stalled the live solve by some 50 ms, six frames at 120 Hz (docs/recording.md).
    gc.collect()  # what is garbage already goes first: frozen, it would never be freed
    gc.freeze()
    try:
        if take is not None:
            take.start()
        summary = recording() if window is None else _previewed(window, figure, take, recording, stop)
    except RecordError as exc:
        print(f"marionette record: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    finally:
        gc.unfreeze()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if take is not None:
            take.stop()
            for text in take.messages():
                print(f"{args.port}: {text}", file=sys.stderr)
    s = summary.stats
    print(f"wrote {args.out}: {s.frames} frames, {s.lost_frames} lost, {s.crc_errors + s.truncated} corrupt, "
          f"{s.wrong_version} of another protocol version, {summary.reconnects} reconnects", file=sys.stderr)
    if take is not None:
        cost = 1e3 * take.solver.seconds / take.solver.frames if take.solver.frames else 0.0
        print(f"live: {take.solved} frames solved onto `{figure.name}` ({take.skipped} skipped to keep up, "
              f"{take.failed} failed), {cost:.1f} ms a frame", file=sys.stderr)
    if s.frames == 0 and s.bytes > 0:
        print("marionette record: error: no valid frame arrived (see the events above: baud rate or protocol "
              "version?)", file=sys.stderr)
        return Exit.INPUT_ERROR
    return Exit.OK


def _live(args: argparse.Namespace) -> tuple[Any, Any, Any] | int:
    """(LiveTake, the figure performed, the scene) for --scene, or the exit status after an error."""
    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.tracking import RECORDINGS
    from marionette_lang.tracking.solving.live import LiveSolver
    from marionette_lang.tracking.solving.live_take import LiveTake
    from marionette_lang.tracking.solving.pipeline import PipelineError, named_tracker, read_rig

    diags = Diagnostics()
    program = compile_path(args.file, diags, scene=args.scene, recordings=RECORDINGS)
    diags.print()
    if program is None:
        return Exit.INPUT_ERROR
    scene = program.scene(args.scene)
    try:
        tracker, own = named_tracker(program, args.tracker[0])
    except PipelineError as exc:
        print(f"{args.file}: error: {exc} (for --scene)", file=sys.stderr)
        return Exit.INPUT_ERROR
    ours = [f for f in scene.figures if tracker.class_name in f.body.lineage]
    figure = next((f for f in ours if f.name == args.figure), None) if args.figure else next(iter(ours), None)
    if figure is None:
        which = f"figure `{args.figure}`" if args.figure else "figure"
        names = ", ".join(f.name for f in ours) or "none"
        print(f"{args.file}: error: scene `{scene.name}` has no {which} of class {tracker.class_name} (tracker "
              f"`{tracker.name}`'s); figures of that class: {names}", file=sys.stderr)
        return Exit.INPUT_ERROR
    try:
        solver = LiveSolver(tracker.bound_to(own, figure.body), figure.body, read_rig(tracker))
    except PipelineError as exc:
        print(f"{args.file}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    return LiveTake(solver), figure, scene


def _window(figure: Any, scene: Any) -> Any:
    """The preview window on the scene's other figures, or Exit.USAGE when no window can open here."""
    from dataclasses import replace

    from marionette_lang.preview.window import NO_DISPLAY_HINT, PreviewWindow, display_problem

    problem = display_problem()
    window = None
    if problem is None:
        window = PreviewWindow(replace(scene, figures=tuple(f for f in scene.figures if f is not figure)), echo=False)
        problem = window.onscreen_problem()
    if problem is not None:
        if window is not None:
            window.close()
        print(f"marionette record: error: {problem}; record without --preview ({NO_DISPLAY_HINT})", file=sys.stderr)
        return Exit.USAGE
    return window


def _previewed(window: Any, figure: Any, take: Any, recording: Callable[[], RecordSummary],
               stop: threading.Event) -> RecordSummary:
    """Record on a thread while the window (which needs this one) plays the scene with the performed
    figure in it. Closing the window ends the take; a window that fails is reported and the take goes
    on until Ctrl-C or SIGTERM."""
    from marionette_lang.tracking.solving.live_preview import LiveFigure

    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["summary"] = recording()
        except BaseException as exc:  # handed to this thread
            out["error"] = exc

    thread = threading.Thread(target=run, name="marionette-record", daemon=True)
    thread.start()
    try:
        LiveFigure(window, figure, take, done=lambda: stop.is_set() or not thread.is_alive())
        window.play()
        window.show()
        stop.set()
    except Exception as exc:
        print(f"marionette record: the preview failed ({type(exc).__name__}: {exc}); recording on, Ctrl-C "
              "stops", file=sys.stderr)
    while thread.is_alive():
        thread.join(0.1)
    with contextlib.suppress(Exception):  # a window that failed may not close either; the take is done
        window.close()
    if "error" in out:
        raise out["error"]
    return out["summary"]
