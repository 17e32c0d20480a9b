"""Choosing between the two solutions a direction leaves, and making angles continuous over frames.

Angles are (3, F) rows (solve.rows); a direction's two branches come as one (2, 3, F) pair, so
that both are judged in the same passes. Limits are read modulo whole turns: the final shift
toward the limit range (`continuous`) happens once, over all frames, after the walk.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from marionette_lang.runtime.solve.plan import FIXED, HELD, HINGE, REST, Step
from marionette_lang.runtime.solve.rows import TAU, TAU_, blocks, every, some, wrap

INSIDE = 1e-9  # radians: an angle this close to its range counts as inside
ALL = (0, 1, 2)


def excess(step: Step, a: np.ndarray, axes: Sequence[int] = ALL) -> np.ndarray:
    """(..., F) how far (radians, summed over `axes`, whole turns ignored) angles (..., 3, F) lie
    outside the limits. The lock rule `lock AXIS unless COND > T` counts AXIS's distance from 0
    where COND <= T.
    """
    total = np.zeros(a.shape[:-2] + a.shape[-1:])
    box = _box(step, tuple(axes))
    nearest = None
    if box is not None:  # all bounded axes at once, as in `inside`
        t = a[..., box.rows, :] - box.lo
        t -= TAU_ * np.floor(t / TAU_)  # in [0, 2 pi): the turn past lo
        above = t - box.width
        beyond = np.maximum(np.minimum(above, TAU_ - t), 0.0) * (above > INSIDE)
        for k in range(beyond.shape[-2]):  # summed in axis order
            total += beyond[..., k, :]
        if box.cond >= 0:  # the value nearest the range decides the rule
            t, above = t[..., box.cond, :], above[..., box.cond, :]
            nearest = t + (box.cond_lo - TAU_ * ((above > INSIDE) & (above >= TAU_ - t)))
    lock = step.lock
    if lock is not None and (lock[0] in axes or lock[1] in axes):
        axis, cond, threshold = lock
        value = wrap(a[..., cond, :]) if nearest is None else nearest
        total += np.abs(wrap(a[..., axis, :])) * (value <= threshold)
    return total


def inside(step: Step, a: np.ndarray, axes: Sequence[int] = ALL) -> np.ndarray:
    """(..., F) whether angles (..., 3, F) lie inside the limits on `axes` (whole turns ignored)
    and keep the lock rule: `excess(...) <= INSIDE`, in fewer passes (all bounded axes at once)."""
    box = _box(step, tuple(axes))
    ok = value = None
    if box is not None:
        t = a[..., box.rows, :] - box.lo
        t -= TAU_ * np.floor(t / TAU_)
        within = t <= box.top
        ok = within[..., 0, :]
        for k in range(1, within.shape[-2]):
            ok = ok & within[..., k, :]
        if box.cond >= 0:
            value = t[..., box.cond, :] + box.cond_lo  # where ok, the value inside the range
    lock = step.lock
    if lock is not None and (lock[0] in axes or lock[1] in axes):
        axis, cond, threshold = lock
        value = wrap(a[..., cond, :]) if value is None else value
        kept = (value > threshold) | (np.abs(wrap(a[..., axis, :])) <= INSIDE)
        ok = kept if ok is None else ok & kept
    return np.ones(a.shape[:-2] + a.shape[-1:], dtype=bool) if ok is None else ok


@dataclass(frozen=True, eq=False)
class _Box:
    """A step's bounded axes among some `axes`, as rows."""

    rows: slice  # of the (3, F) angles
    lo: np.ndarray  # (k, 1)
    width: np.ndarray  # (k, 1) hi - lo
    top: np.ndarray  # (k, 1) hi - lo + INSIDE
    cond: int  # the row of the lock rule's condition axis, or -1
    cond_lo: float  # its lower limit


@lru_cache(maxsize=4096)
def _box(step: Step, axes: tuple[int, ...]) -> _Box | None:
    bounded = [(axis, lo, width) for axis, lo, width in step.bounds if axis in axes]
    if not bounded:
        return None
    which = [axis for axis, _, _ in bounded]
    cond = which.index(step.lock[1]) if step.lock is not None and step.lock[1] in which else -1
    lo = np.array([[low] for _, low, _ in bounded])
    width = np.array([[wide] for *_, wide in bounded])
    return _Box(_span(which), lo, width, width + INSIDE, cond, bounded[cond][1] if cond >= 0 else 0.0)


def second(step: Step, pair: np.ndarray, axes: Sequence[int] = ALL,
           ties: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None, exclusive: bool = False) -> np.ndarray:
    """(F,) where the second of two branches `pair` (2, 3, F) is the better: inside the limits (and
    lock rule) when the first is not; between equals, the one whose children lie less outside
    theirs (`ties()`, called only if some frame ties), then the one nearer the rest angles. Only
    `axes` (ascending) are compared: the others are equal in both. `exclusive` says the two
    cannot both be inside (so where the first is, it wins)."""
    if exclusive and ties is None:
        in1 = inside(step, pair[0], axes)
        if every(in1):
            return ~in1
        in2 = inside(step, pair[1], axes)
    else:
        in1, in2 = inside(step, pair, axes)
    tie = in1 == in2
    out = in2 & ~in1
    if not some(tie):
        return out
    rows = _span(axes)  # all compared axes at once: one pass per operation, not one per axis
    apart = np.abs(wrap(pair[:, rows] - step.rest[rows, None]))
    nearer = apart[1] - apart[0]
    near = nearer[0]
    for row in nearer[1:]:  # summed in axis order, as a loop over the axes would
        near = near + row
    if ties is None:
        return out | (tie & (near < 0))
    first, other = ties()
    better, worse = other < first - INSIDE, first < other - INSIDE
    return out | (tie & (better | (~worse & (near < 0))))


def _span(axes: Sequence[int]) -> slice:
    """The rows of ascending `axes` as a slice (every such subset of x, y, z is evenly spaced)."""
    return slice(axes[0], axes[-1] + 1, axes[1] - axes[0] if len(axes) > 1 else 1)


@dataclass(frozen=True, eq=False)
class Unwrap:
    """The angles `continuous` moves, found once per body: rows of the (S * 3, F) angle array."""

    rows: np.ndarray  # (M,) segment * 3 + axis, for each angle that can change between frames
    target: np.ndarray  # (M,) where its mean should lie: the middle of its range, else its rest angle
    lo: np.ndarray  # (M, 1) its limits where bounded on both sides, else -inf and inf
    hi: np.ndarray  # (M, 1)


def unwrap_plan(steps: Sequence[Step]) -> Unwrap:
    rows, target, lo, hi = [], [], [], []
    for step in steps:
        for axis in _moving(step):
            low, high = step.lo[axis], step.hi[axis]
            bounded = np.isfinite(low) and np.isfinite(high)
            rows.append(3 * step.segment + axis)
            target.append((low + high) / 2 if np.isfinite(low) else step.rest[axis])
            lo.append(low if bounded else -np.inf)
            hi.append(high if bounded else np.inf)
    return Unwrap(np.array(rows, dtype=np.intp), np.array(target, dtype=np.float64),
                  np.array(lo, dtype=np.float64)[:, None], np.array(hi, dtype=np.float64)[:, None])


def continuous(plan: Unwrap, angles: np.ndarray) -> np.ndarray:
    """(S, 3, F) angles made continuous over frames, then shifted by whole turns toward their limits.

    A jump of more than half a turn between frames is taken as a wrap (np.unwrap's rule). Each
    angle's mean over frames then moves by whole turns nearest to the middle of its range (its
    rest angle where unbounded). Angles that cannot move (fixed links, held axes) are skipped.
    The moving angles go as rows, as many at once as `blocks` allows: all of them for one frame.
    """
    frames = angles.shape[-1]
    flat = angles.reshape(-1, frames)
    for part in blocks(len(plan.rows), frames):
        index, lo, hi = plan.rows[part], plan.lo[part], plan.hi[part]
        rows = flat[index]
        if frames > 1:
            jumps = np.round(np.diff(rows, axis=1) / TAU)
            if some(jumps):
                rows[:, 1:] -= TAU * np.cumsum(jumps, axis=1)
        rows += TAU * np.round((plan.target[part] - rows.sum(axis=1) / frames) / TAU)[:, None]
        # A bounded axis: any frame that a whole turn brings inside its range takes that turn.
        # Unwrapping alone can carry a long motion whole turns away from the range (the mean
        # shift only helps the average frame), and limits are checked on the angle itself.
        out = (rows < lo) | (rows > hi)
        if some(out):
            shift = TAU * np.ceil((lo - rows) / TAU - 1e-12)
            rows += np.where(out & (rows + shift <= hi), shift, 0.0)
        flat[index] = rows
    return angles


def _moving(step: Step) -> tuple[int, ...]:
    """The axes whose solved angle can change from frame to frame."""
    if step.kind in (FIXED, REST):
        return ()
    if step.kind == HELD and step.rest[step.held] == step.value:
        return tuple(a for a in ALL if a != step.held)
    if step.kind == HINGE:
        return tuple(a for a in ALL if a == step.held or step.rest[a] != step.lo[a])
    return ALL
