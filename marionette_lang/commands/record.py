"""`marionette record`: its arguments, and running the recorder (`record.record`) with, for `--scene`,
the live solve (`live_take.LiveTake`) and, for `--preview`, its window (`live_preview.LiveFigure`).
docs/recording.md is the user's account."""

from __future__ import annotations

import argparse
import contextlib
import gc
import math
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from marionette_lang.core.exits import Exit
from marionette_lang.tracking.wire.protocol import BAUD
from marionette_lang.tracking.wire.record import RecordError, RecordSummary, record
from marionette_lang.tracking.wire.sync import SceneClock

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
                   help="with --scene: show the performed figure in a window while the scene's others play "
                   "(with no display: frames rendered into --preview-dir)")
    p.add_argument("--count-in", type=_seconds, default=COUNT_IN, metavar="SECONDS",
                   help=f"with --scene: seconds of count-in before the scene plays (default {COUNT_IN:g})")
    p.add_argument("--from", dest="start", type=int, metavar="FRAME",
                   help="with --scene: the scene frame where the count-in ends (default the scene's first)")
    p.add_argument("--preview-dir", type=Path, metavar="DIR",
                   help="with --preview and no display: the folder of frames (default TAKE.preview beside the take)")


COUNT_IN = 3.0  # seconds: a bar of 4/4 at 80 bpm, time to settle into the first pose


def _seconds(text: str) -> float:
    value = float(text.lower().removesuffix("s"))
    if not 0 <= value <= 60:
        raise argparse.ArgumentTypeError(f"count-in {text} must be 0 to 60 seconds")
    return value


def run(args: argparse.Namespace) -> int:
    """Exit 0 when the take was recorded; 1 when it could not start (port, output, or with --scene
    the scene, tracker, figure or rig) or no valid frame ever came (wrong port, baud or protocol
    version); 2 for wrong usage. --preview with no display renders frames offscreen instead."""
    if (args.preview or args.figure is not None or args.start is not None) and args.scene is None:
        print("marionette record: error: --preview, --figure and --from need --scene NAME", file=sys.stderr)
        return Exit.USAGE
    if args.preview_dir is not None and not args.preview:
        print("marionette record: error: --preview-dir needs --preview", file=sys.stderr)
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
    window, frames, clock, context = None, None, None, None
    if take is not None:
        start = scene.start if args.start is None else args.start
        if not scene.start <= start <= scene.end:
            print(f"marionette record: error: --from {start} is outside scene `{scene.name}`'s frames "
                  f"{scene.start}..{scene.end}", file=sys.stderr)
            return Exit.INPUT_ERROR
        clock = SceneClock(scene.name, figure.name, start, scene.fps, take.solver.rate, args.count_in)
        context = InContextStatus(take, clock)
        header.update(scene=scene.name, figure=figure.name, **clock.header())
        if args.preview:
            shown = _window(args, figure, scene, take, clock)
            if isinstance(shown, int):
                return shown
            window, frames = shown
    stop = threading.Event()

    def feed(batch: Any, events: Any) -> None:
        assert clock is not None and take is not None
        clock.feed(batch.number)
        take.feed(batch, events)

    def recording() -> RecordSummary:
        return record(args.port, args.out, " ".join(args.tracker), baud=args.baud, reconnect=args.reconnect,
                      stop=stop, header=header, on_frames=None if take is None else feed, live=context)

    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    # Everything made so far (modules, the compiled scene, the solver, a preview's VTK objects) lives as
    # long as the take: frozen, the collector's passes during it skip them. Unfrozen, one full pass
    # over them stalled the live solve by some 50 ms, six frames at 120 Hz (docs/recording.md).
    gc.collect()  # what is garbage already goes first: frozen, it would never be freed
    gc.freeze()
    try:
        if take is not None:
            take.start()
            print(f"{args.port}: the count-in ({args.count_in:g} s) starts with the tracker's first frame",
                  file=sys.stderr)
        if frames is not None:
            summary = _framed(frames, recording, stop)
        else:
            summary = recording() if window is None else _previewed(window, figure, take, clock, recording, stop)
    except RecordError as exc:
        print(f"marionette record: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    finally:
        gc.unfreeze()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if take is not None and context is not None:
            take.stop()
            for text in context.messages():
                print(f"{args.port}: {text}", file=sys.stderr)
    s = summary.stats
    print(f"wrote {args.out}: {s.frames} frames, {s.lost_frames} lost, {s.crc_errors + s.truncated} corrupt, "
          f"{s.wrong_version} of another protocol version, {summary.reconnects} reconnects", file=sys.stderr)
    if take is not None:
        cost = 1e3 * take.solver.seconds / take.solver.frames if take.solver.frames else 0.0
        print(f"live: {take.solved} frames solved onto `{figure.name}` ({take.skipped} skipped to keep up, "
              f"{take.failed} failed), {cost:.1f} ms a frame", file=sys.stderr)
    if frames is not None:
        where = f"{frames.written[0]} .. {frames.written[-1]}" if frames.written else "none"
        print(f"preview: {len(frames.written)} frames in {frames.folder} ({where})", file=sys.stderr)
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


def _window(args: argparse.Namespace, figure: Any, scene: Any, take: Any, clock: Any) -> tuple[Any, Any] | int:
    """(window, None) on a display; with none, (None, PreviewFrames) rendering offscreen into
    --preview-dir, or (None, None) when not even that can render (said; the take goes on). An
    unusable folder is exit 1, before the port is opened."""
    from dataclasses import replace

    from marionette_lang.preview.window import PreviewWindow, display_problem
    from marionette_lang.tracking.solving.in_context import FRAMES_RATE, PreviewFrames, offscreen_window

    others = replace(scene, figures=tuple(f for f in scene.figures if f is not figure))
    problem = display_problem()
    if problem is None:
        window = PreviewWindow(others, echo=False)
        problem = window.onscreen_problem()
        if problem is None:
            return window, None
        window.close()
    folder = args.preview_dir or args.out.with_suffix(".preview")
    if folder.exists() and (not folder.is_dir() or any(folder.glob("frame.*.png"))):
        what = "holds frames already" if folder.is_dir() else "is not a folder"
        print(f"marionette record: error: --preview-dir `{folder}` {what}; remove them or name another folder",
              file=sys.stderr)
        return Exit.INPUT_ERROR
    if not folder.parent.is_dir():
        print(f"marionette record: error: cannot make --preview-dir `{folder}`: `{folder.parent}` is not a folder",
              file=sys.stderr)
        return Exit.INPUT_ERROR
    offscreen, why = offscreen_window(others)
    if offscreen is None:
        print(f"marionette record: warning: {problem}, and rendering offscreen failed too ({why}); recording "
              "without a preview", file=sys.stderr)
        return None, None
    folder.mkdir(exist_ok=True)
    print(f"marionette record: {problem}: the preview is rendered offscreen, {FRAMES_RATE:g} frames a second, "
          f"into {folder}/", file=sys.stderr)
    return None, PreviewFrames(offscreen, figure, take, clock, folder, take.say)


def _on_thread(recording: Callable[[], RecordSummary]) -> tuple[threading.Thread, dict[str, Any]]:
    """The recording started on a thread of its own (VTK needs this one); what it ends with lands
    in the dict: its summary, or the exception it raised."""
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["summary"] = recording()
        except BaseException as exc:  # handed to this thread
            out["error"] = exc

    thread = threading.Thread(target=run, name="marionette-record", daemon=True)
    thread.start()
    return thread, out


def _joined(thread: threading.Thread, out: dict[str, Any], window: Any) -> RecordSummary:
    """Wait for the recording to end, close the window (one that failed may not close either: the
    take is done), and hand back its summary or raise what it raised."""
    while thread.is_alive():
        thread.join(0.1)
    with contextlib.suppress(Exception):
        window.close()
    if "error" in out:
        raise out["error"]
    return out["summary"]


def _framed(frames: Any, recording: Callable[[], RecordSummary], stop: threading.Event) -> RecordSummary:
    """Record on a thread while this one renders the preview's frames (VTK stays on one thread)."""
    thread, out = _on_thread(recording)
    try:
        frames.run(thread.is_alive)
    except Exception as exc:  # the preview is a view: the take goes on without it
        print(f"marionette record: the preview failed ({type(exc).__name__}: {exc}); recording on, Ctrl-C "
              "stops", file=sys.stderr)
    return _joined(thread, out, frames.window)


class InContextStatus:
    """What the recorder shows of a take in context: the live solve's status and the scene frame;
    the clock's count-in lines, then the solve's messages."""

    def __init__(self, take: Any, clock: Any):
        self.take, self.clock = take, clock

    def status(self) -> str:
        frame = self.clock.frame
        where = "waiting for the first frame" if frame is None else f"scene frame {math.floor(frame + 1e-9)}"
        return f"{self.take.status()}, {where}"

    def messages(self) -> list[str]:
        return [*self.clock.messages(), *self.take.messages()]


def _previewed(window: Any, figure: Any, take: Any, clock: Any, recording: Callable[[], RecordSummary],
               stop: threading.Event) -> RecordSummary:
    """Record on a thread while the window (which needs this one) plays the scene with the performed
    figure in it. Closing the window ends the take; a window that fails is reported and the take goes
    on until Ctrl-C or SIGTERM."""
    from marionette_lang.tracking.solving.in_context import InContext
    from marionette_lang.tracking.solving.live_preview import LiveFigure

    thread, out = _on_thread(recording)
    try:
        LiveFigure(window, figure, take, done=lambda: stop.is_set() or not thread.is_alive())
        if clock is None:
            window.play()
        else:
            InContext(window, clock)  # the scene follows the take's frames, from the count-in on
        window.show()
        stop.set()
    except Exception as exc:
        print(f"marionette record: the preview failed ({type(exc).__name__}: {exc}); recording on, Ctrl-C "
              "stops", file=sys.stderr)
    return _joined(thread, out, window)
