"""`marionette record --scene`'s live solve: a `live.LiveSolver` on its own thread, fed by the
recorder's `on_frames` hook (docs/recording.md, "The live pipeline")."""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from marionette_lang.tracking.optics.camera import MISSING
from marionette_lang.tracking.solving.pipeline import PipelineError
from marionette_lang.tracking.wire.decode import FrameBatch

if TYPE_CHECKING:
    from marionette_lang.tracking.solving.live import LiveSolver

OnSolved = Callable[[np.ndarray, np.ndarray, np.ndarray], object]  # frame numbers, (F, S, 3) angles, (F, 3) roots


class LiveTake:
    """A `LiveSolver` on its own thread, fed by the recorder's `on_frames` hook.

    The hook only queues the batch, so the recorder's loop never waits for a solve. The thread
    solves everything queued in one `steps` call (the backlog costs about one frame's solve), frames
    lost on the line age the filter through `skip`, and a backlog over `behind` seconds is skipped
    rather than shown late. The newest pose is published (`pose`) before the solver's `settle`
    prepares the next frame. A failing solve is reported once (`messages`) and the next frames are
    tried again: the take is the recorder's, and nothing here can stop it. `on_solved(numbers, angles,
    root_at)`, if given, is called on this thread with each run of frames solved together, as soon as
    their angles are out (bench row 5b times the recorder by it; a streaming client could be fed so)."""

    def __init__(self, solver: LiveSolver, behind: float = 0.1, on_solved: OnSolved | None = None):
        self.solver, self.on_solved = solver, on_solved
        self.most = max(1, round(behind * solver.rate))
        self.pose: tuple[np.ndarray, np.ndarray, int] | None = None  # angles, root_at, frame number
        self.solved = self.skipped = self.failed = 0
        self._hook_failed = False
        self._queue: deque[FrameBatch] = deque()  # append and popleft are atomic: no lock
        self._said: deque[str] = deque()
        self._wake, self._stop = threading.Event(), threading.Event()
        self._last: int | None = None  # the last frame number taken in
        self._then = (time.monotonic(), 0, 0.0)  # for the status line's rate: time, frames, seconds
        self._thread = threading.Thread(target=self._run, name="marionette-live", daemon=True)

    def start(self) -> LiveTake:
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Solve what is queued, then end the thread."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout)

    def feed(self, batch: FrameBatch, _events: object = None) -> None:
        """The `on_frames` hook: O(1), never raises."""
        if len(batch):
            self._queue.append(batch)
            self._wake.set()

    def say(self, text: str) -> None:
        """Queue a line for the recorder to print once (from any thread)."""
        self._said.append(text)

    def messages(self) -> list[str]:
        return [self._said.popleft() for _ in range(len(self._said))]

    def status(self) -> str:
        """The status line's live part: frames solved a second since the last call, the time each took
        (shared by the frames of one vectorised solve) and the filter's lag."""
        now, s = time.monotonic(), self.solver
        then, frames, seconds = self._then
        self._then = (now, s.frames, s.seconds)
        done = s.frames - frames
        cost = f", {1e3 * (s.seconds - seconds) / done:.1f} ms a frame" if done else ""
        extra = "".join(f", {n} {what}" for n, what in ((self.skipped, "skipped"), (self.failed, "failed")) if n)
        return f"live {done / max(now - then, 1e-6):.1f} Hz{cost}, lag {s.latency_frames:.1f} frames{extra}"

    def _run(self) -> None:
        while True:
            self._wake.wait(0.1)
            self._wake.clear()
            batches = [self._queue.popleft() for _ in range(len(self._queue))]
            if batches:
                self._take(batches)
            elif self._stop.is_set():
                return

    def _take(self, batches: list[FrameBatch]) -> None:
        count = sum(len(b) for b in batches)
        try:
            codes = np.concatenate([_padded(b.codes(), len(self.solver.rig.cameras)) for b in batches])
            numbers = np.concatenate([b.number for b in batches]).astype(np.int64)
            lost = self._lost(numbers)
            codes, numbers, lost = codes[lost >= 0], numbers[lost >= 0], lost[lost >= 0]
            if not len(numbers):
                return
            late = max(len(numbers) - self.most, 0)
            if late:  # too far behind: the newest frames are solved, the older ones only age the filter
                lost[late] += late + int(lost[:late].sum())
                codes, numbers, lost = codes[late:], numbers[late:], lost[late:]
                self.skipped += late
            edges = [0, *(np.flatnonzero(lost[1:]) + 1).tolist(), len(lost)]
            for a, b in itertools.pairwise(edges):  # runs without lost frames
                self.solver.skip(int(lost[a]))
                angles, root_at = self.solver.steps(codes[a:b])
                self.solved += b - a
                self._report(numbers[a:b], angles, root_at)
            self.pose = (angles[-1], root_at[-1], int(numbers[-1]))
            self.solver.settle()  # the next frame's offsets, now that the pose is out
        except Exception as exc:  # any failure: reported once; the recording goes on
            self.failed += count
            if self.failed == count:
                self.say(f"live solve failed ({type(exc).__name__}: {exc}); recording on, trying the next frames")

    def _report(self, numbers: np.ndarray, angles: np.ndarray, root_at: np.ndarray) -> None:
        """`on_solved`, whose failure is its own: reported once, and neither the solve nor the pose
        published after it is undone."""
        if self.on_solved is None:
            return
        try:
            self.on_solved(numbers, angles, root_at)
        except Exception as exc:
            if not self._hook_failed:
                self.say(f"the on_solved hook failed ({type(exc).__name__}: {exc}); solving on")
            self._hook_failed = True

    def _lost(self, numbers: np.ndarray) -> np.ndarray:
        """Frames lost before each frame (the 32-bit counter wraps); -1 drops a repeat, and a number
        going back (the controller restarted) starts afresh."""
        out = np.zeros(len(numbers), dtype=np.int64)
        for i, n in enumerate(numbers.tolist()):
            step = 1 if self._last is None else (n - self._last + (1 << 31)) % (1 << 32) - (1 << 31)
            out[i] = -1 if step == 0 else max(step - 1, 0)
            self._last = n if step else self._last
        return out


def _padded(codes: np.ndarray, cameras: int) -> np.ndarray:
    """A frame with fewer cameras than the rig saw nothing in the others."""
    if codes.shape[1] > cameras:
        raise PipelineError(f"a frame has {codes.shape[1]} cameras, the rig {cameras}")
    if codes.shape[1] == cameras:
        return codes
    out = np.full((len(codes), cameras, *codes.shape[2:]), MISSING, dtype=codes.dtype)
    out[:, :codes.shape[1]] = codes
    return out
