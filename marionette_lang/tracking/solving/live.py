"""The host's pipeline run live, frame by frame, while a take is recorded (docs/recording.md).

The steps are `pipeline.process`'s, in its order, with what needs the whole take replaced by
what the past alone gives:

- LED groups use the offsets of the previous frame's solved pose (the first frame: the cameras'
  direction, refined by solving it `PASSES` times as offline); at 120 Hz a pose changes little
  in a frame, so this is the offline refinement spread over frames.
- The low-pass filter is `CausalLowpass`, which lags slow motion by `latency_frames` (4.5 frames
  at 6 Hz and 120 Hz, 37 ms) where the offline filter has no lag.
- A hidden point holds its last filtered place for up to `hold` seconds (0.2 s, `fill_gaps`'s
  short gap); after that its segment keeps its last solved angles (a hidden hand keeps its bend
  while the arm moves) and a hidden root its last place. Nothing is splined or reached through
  anatomy: those need the frames after the gap.

This module is the solver. `live_take.LiveTake` runs one on its own thread for `marionette record
--scene`, fed by the recorder's `on_frames` hook; `live_preview.LiveFigure` draws its newest pose
in the preview window for `--preview`.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from marionette_lang.core.ir import Body, Tracker
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.solve import solve
from marionette_lang.tracking.optics.camera import Rig, dequantize
from marionette_lang.tracking.optics.triangulate import reconstruct
from marionette_lang.tracking.solving.filters import CausalLowpass
from marionette_lang.tracking.solving.groups import facing_offsets, group_points, layout, pose, world_offsets
from marionette_lang.tracking.solving.pipeline import PASSES, PipelineError, _coincident, anatomy, derived_mid

HOLD = 0.2  # seconds a hidden point keeps its last filtered place (fill_gaps's short_gap)
TAU = 2 * np.pi


class LiveSolver:
    """Codes in, angles within the body's limits out, one frame at a time (`step`) or a few
    arrived together (`steps`: one vectorised solve for all, which costs about what one frame does;
    their groups all use the pose solved before the call, a few frames older). After each call
    `angles` (S, 3), `root_at` (3,) and `points` (S, 3, what the solver was given) are the last
    frame's; `frames` and `seconds` count the work done.

    The next frame's LED offsets need the solved pose's forward kinematics, which the angles do
    not: `steps` leaves it for `settle`, to be called once the angles are passed on and before the
    next frame (the next `steps` runs it first if nobody did)."""

    def __init__(self, tracker: Tracker, body: Body, rig: Rig, rate: float | None = None, hold: float = HOLD):
        rate = rate or tracker.rate
        if not rate:
            raise PipelineError(f"tracker `{tracker.name}` has no `rate`: the live filter needs one")
        if len(rig.luts) != len(rig.cameras):
            raise PipelineError("the rig has no lookup tables: calibrate it first (`marionette calibrate`)")
        self.tracker, self.body, self.rig, self.rate = tracker, body, rig, float(rate)
        self.wear = layout(tracker, body)
        self._bound_leds = replace(self.wear, ids=np.arange(len(self.wear.ids)))  # the same, over wear.ids only
        self._columns = np.array([body.index(n) for n in anatomy(tracker, body)[0]], dtype=np.int64)
        self._bound = np.array([g.segment for g in tracker.groups], dtype=np.int64)
        self._radius = np.array([s.radius for s in body.segments])
        self._eyes = np.array([c.position for c in rig.cameras])
        rest = np.array([s.rest for s in body.segments])
        at_rest = pose(body, rest[None], np.array(body.root_at, float)[None])[1][0]
        self._derived = [(d.segment, d.args[0], d.args[1], at_rest[list(d.args)], at_rest[d.segment])
                         for d in tracker.derived]  # mid(a, b) is the one derivation
        self._free = np.array([[lim is None for lim in s.limits] for s in body.segments]).reshape(-1, 3)
        self._filter = None if tracker.lowpass is None else CausalLowpass(
            len(tracker.groups), self.rate, min(tracker.lowpass, 0.45 * self.rate))
        self.hold_frames = round(hold * self.rate)
        self._last = np.full((len(self._columns), 3), np.nan)  # each point's last place
        self._age = np.zeros(len(self._columns), dtype=np.int64)  # frames since it was seen
        self._offsets: np.ndarray | None = None  # (1, N, 3) from the last solved pose
        self._unposed: tuple[np.ndarray, np.ndarray] | None = None  # a solved pose `settle` has not posed
        self.angles, self.root_at = rest.copy(), np.array(body.root_at, dtype=np.float64)
        self.points = np.full((len(body.segments), 3), np.nan)
        self.frames, self.seconds = 0, 0.0

    @property
    def latency_frames(self) -> float:
        """How far the solved pose trails slow motion, in frames: the causal filter's group delay."""
        return 0.0 if self._filter is None else self._filter.latency_frames

    def step(self, codes: np.ndarray) -> np.ndarray:
        """One frame's (C, 128, 2) int16 codes (MISSING where unseen) to (S, 3) angles."""
        return self.steps(codes[None])[0][0]

    def steps(self, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F, C, 128, 2) consecutive frames to (F, S, 3) angles and (F, 3) root places. Each frame is
        filtered and held in turn; its groups use the pose solved before the call (F frames old at most)."""
        self.settle()
        began = time.perf_counter()
        if codes.ndim != 4 or codes.shape[1] != len(self.rig.cameras):
            raise PipelineError(f"expected frames x {len(self.rig.cameras)} cameras x 128 x 2 codes, "
                                f"not {codes.shape}")
        leds = reconstruct(self.rig, dequantize(codes[:, :, self.wear.ids]), axis=1).points  # (F, N, 3)
        if self._offsets is None:
            self._prime(leds[:1])
        groups = group_points(leds, self._bound_leds, self._offsets)
        if self._filter is not None:
            for k in range(len(groups)):
                groups[k] = self._filter.step(groups[k])
        angles, root_at = self._solve(self._assemble(groups, hold=True))
        self.frames += len(codes)
        self.seconds += time.perf_counter() - began
        return angles, root_at

    def settle(self) -> None:
        """The next frame's LED offsets from the last solved pose (its forward kinematics); nothing
        when they are up to date. Its time counts in `seconds`."""
        if self._unposed is None:
            return
        began = time.perf_counter()
        angles, root_at = self._unposed
        self._unposed = None
        self._offsets = world_offsets(pose(self.body, angles[None], root_at[None])[0], self.wear)
        self.seconds += time.perf_counter() - began

    def skip(self, frames: int) -> None:
        """Frames that will never be solved (lost on the line, or dropped to catch up): the filter and
        the holds age as through unseen frames, so timing stays right."""
        if self._filter is not None:
            unseen = np.full((len(self.tracker.groups), 3), np.nan)
            for _ in range(min(frames, self._filter.reset_after + 1)):
                self._filter.step(unseen)
        self._age += frames

    def _prime(self, leds: np.ndarray) -> None:
        """The first offsets: the cameras' direction, refined by solving the first frame unfiltered."""
        self._offsets = facing_offsets(leds, self._bound_leds, self._radius, self._eyes)
        for _ in range(PASSES - 1):
            self._solve(self._assemble(group_points(leds, self._bound_leds, self._offsets), hold=False))
            self.settle()

    def _assemble(self, groups: np.ndarray, hold: bool) -> np.ndarray:
        """(F, S, 3) the solver's input from (F, G, 3) group points: derived points, short gaps held,
        zero-length segments at their neighbour's point, a lost root at its last place."""
        full = np.full((len(groups), len(self.body.segments), 3), np.nan)
        full[:, self._bound] = groups
        for segment, a, b, rest_ab, rest_point in self._derived:
            full[:, segment] = derived_mid(full[:, a], full[:, b], rest_ab, rest_point)
        if hold:
            for k in range(len(full)):
                full[k, self._columns] = self._hold(full[k, self._columns])
        points = _coincident(full, self.body)
        lost = ~np.isfinite(points[:, 0]).all(-1)
        if lost.any():  # no root: keep its last place (the frames before are solved together)
            points[lost, 0] = self.root_at
            points = _coincident(points, self.body)
        return points

    def _hold(self, points: np.ndarray) -> np.ndarray:
        """Seen points are remembered; a hidden one takes its last place for `hold_frames`."""
        seen = np.isfinite(points).all(-1)
        self._age = np.where(seen, 0, self._age + 1)
        self._last[seen] = points[seen]
        held = ~seen & (self._age <= self.hold_frames)
        points[held] = self._last[held]
        return points

    def _solve(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Angles within the limits; a segment whose point is gone keeps its angles from the frame
        before, and an unbounded axis takes the whole turn nearest it (no 2 pi flips mid-motion)."""
        gone = ~np.isfinite(points[:, self._columns]).all(-1)
        solution = solve(self.body, points, warnings=False)  # nothing here reads the length warnings
        angles = hold_limits(solution.angles, self.body)[0]
        before = self.angles
        for k in range(len(angles)):
            angles[k, self._columns[gone[k]]] = before[self._columns[gone[k]]]
            angles[k] -= np.where(self._free, TAU * np.round((angles[k] - before) / TAU), 0.0)
            before = angles[k]
        self.angles, self.root_at, self.points = angles[-1], solution.root_at[-1], points[-1]
        self._unposed = (angles[-1].copy(), solution.root_at[-1].copy())  # the caller may write to its own
        return angles, solution.root_at
