"""Joint positions back to joint angles: the exact inverse of SPEC section 5's forward map.

The thesis's method (chapter 5, "walk the tree"): walk the body from the root, parents first;
bring each segment's distal point into its parent's frame with the inverse of the parent's
transform and `T(0, 0, length(parent))`, and read the angles that point the segment at it. A
direction fixes two angles; the third (the twist) comes from locked axes, from points rigidly
attached to the segment, or is the thesis's z = 0 (see `plan`). Every step works on many
frames at once (a block of some thousands: `rows.blocks`); the only Python loops are over
blocks and segments. docs/solver.md is the user's account.

The live tracker solves one frame at a time, 120 a second, where each numpy call's fixed cost is
all there is: so whatever depends only on the body is found once (`plan_for`, and caches beside
the steps), and work that a frame cannot need is skipped (a hidden point's step, a tie-break
where nothing ties, the length check when `warnings=False`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.solve.angles import Judge, Turn, held, hinge, still, with_judges
from marionette_lang.runtime.solve.branch import Unwrap, continuous, excess, unwrap_plan
from marionette_lang.runtime.solve.orient import fitted, twisted
from marionette_lang.runtime.solve.plan import FIXED, HINGE, ORIENTED, REST, Step, plan
from marionette_lang.runtime.solve.rows import blocks, compose, every, norm, select, some, take, untransform
from marionette_lang.runtime.solve.tree_walk import Walk

DEGENERATE = 1e-9  # metres: a distal point this close to its proximal joint gives no direction
SLACK = 1e-3  # metres: a length never warns for less than this


@dataclass(frozen=True)
class LengthWarning:
    segment: str
    frame: int  # the worst frame (0-based index into the input frames)
    measured: float  # metres, at that frame
    template: float  # the segment's length in the body
    frames: int  # how many frames stray beyond the tolerance


@dataclass(frozen=True, eq=False)
class Solution:
    angles: np.ndarray  # (F, S, 3) radians, segments in body order, SPEC section 5 convention
    root_at: np.ndarray  # (F, 3) metres: the root translation
    warnings: tuple[LengthWarning, ...]


@dataclass(frozen=True, eq=False)
class Plan:
    """What solving needs of a body beyond its points, found once (`plan_for`): a one-frame solve
    would otherwise spend much of its time rebuilding it."""

    body: Body  # held, so that its id (the cache's key) cannot be reused while the plan is cached
    steps: tuple[Step, ...]
    leaves: frozenset[int]  # segments without children: nothing needs their frame
    root_at: np.ndarray  # (3, 1) the class's rest translation
    unwrap: Unwrap
    children: np.ndarray  # (K,) the segments with a parent, for the length check
    parents: np.ndarray  # (K,) their parents
    lengths: np.ndarray  # (K, 1) their template lengths


def solve(body: Body, points: np.ndarray, *, tolerance: float = 0.05, warnings: bool = True) -> Solution:
    """points: (F, S, 3) skeleton-space positions (the figure's SkelRoot frame, before its placement);
    points[:, s] is the DISTAL joint of segment s (thesis figure 17: each segment paired with its distal
    joint); for the root (segment 0, length 0) it is the root position, i.e. the root translation.
    NaN marks an unobserved point. `points` is never modified. `warnings=False` skips the length
    check (live tracking never reads it), leaving `Solution.warnings` empty."""
    pts = np.asarray(points, dtype=np.float64)
    count = len(body.segments)
    if pts.ndim != 3 or pts.shape[1:] != (count, 3):
        raise ValueError(f"points must be (frames, {count}, 3) for body `{body.name}`, not {pts.shape}")
    frames = len(pts)
    if frames == 0:
        return Solution(np.zeros((0, count, 3)), np.zeros((0, 3)), ())
    plan = plan_for(body)
    rows = np.array(pts.transpose(1, 2, 0), order="C")  # always a copy: unseen points are zeroed in it
    seen = np.isfinite(rows).all(axis=1)
    if not every(seen):
        np.copyto(rows, 0.0, where=~seen[:, None])
    root_at = np.where(seen[0], rows[0], plan.root_at)
    angles = np.empty((count, 3, frames))
    for block in blocks(frames, 9):  # (3, 3, B) rotations are the largest rows a step makes
        _walk(plan, rows[..., block], seen[:, block], root_at[:, block], angles[..., block])
    found = length_warnings(body, rows, seen, tolerance) if warnings else ()
    del rows  # before the output is made: on a long take, its memory is then there to take
    out = np.ascontiguousarray(continuous(plan.unwrap, angles).transpose(2, 0, 1))
    return Solution(out, np.ascontiguousarray(root_at.T), found)


def _walk(plan: Plan, rows: np.ndarray, seen: np.ndarray, root_at: np.ndarray, angles: np.ndarray) -> None:
    """Solve one block of frames into `angles` (S, 3, B): every step, parents first."""
    frames = rows.shape[-1]
    turns: list[np.ndarray] = []
    ends: list[np.ndarray] = []
    mask = seen.astype(np.float64)
    for step in plan.steps:
        s, p = step.segment, step.parent
        walk = Walk(rows, seen, mask, None if p < 0 else turns[p], root_at if p < 0 else ends[p])
        turn = _turn(step, walk)
        angles[s] = turn.angles
        if s in plan.leaves:  # nothing needs its frame
            turns.append(_NONE)
            ends.append(_NONE)
            continue
        local = turn.rows
        if walk.turn is None:
            world = np.repeat(local, frames, axis=2) if local.shape[-1] == 1 else local
        elif local.shape[-1] == 1:
            world = np.einsum("ijf,jk->ikf", walk.turn, local[:, :, 0])
        else:
            world = compose(walk.turn, local)
        turns.append(world)
        ends.append(walk.origin + step.length * world[:, 2])


_NONE = np.empty(0)  # a leaf's frame and end: never read
_UP = np.array([[0.0], [0.0], [1.0]])  # the direction a segment keeps where its point gives none


def _turn(step: Step, walk: Walk) -> Turn:
    """The step's angles; where what it needs is unobserved (or degenerate), its rest angles."""
    if step.kind == FIXED:
        return still(step, locked=True)
    if step.kind == REST:
        return still(step)
    if step.kind == ORIENTED and step.length == 0:
        if step.parent >= 0:
            return fitted(step, walk)
        ok = walk.seen[0]
        if not some(ok):  # no frame to solve (as a live frame with this point hidden)
            return still(step)
        turn = fitted(step, walk)
    else:
        v = walk.local(step.segment)
        size = norm(v)
        ok = walk.seen[step.segment] & (size > DEGENERATE)
        if step.parent < 0:
            ok &= walk.seen[0]
        if not some(ok):
            return still(step)
        d = v / size if every(ok) else np.where(ok, v / np.where(ok, size, 1.0), _UP)
        if step.kind == HINGE:
            turn = hinge(step, d)
        elif step.kind == ORIENTED:
            turn = twisted(step, walk, d, ok)
        else:
            turn = held(step, d, judge=_judge(step, walk))
    if every(ok):
        return turn
    rest = still(step)
    return Turn(np.where(ok, turn.angles, rest.angles), lambda: np.where(ok, turn.rows, rest.rows))


@lru_cache(maxsize=32)
def steps_for(body: Body) -> tuple[Step, ...]:
    """The walk for a body (solve.plan), with tie-breaking children for its ambiguous joints."""
    return with_judges(plan(body))


_PLANS: dict[int, Plan] = {}


def plan_for(body: Body) -> Plan:
    """The body's plan, cached by identity: hashing a Body (every field of every segment) would
    cost a one-frame solve more than some of its steps."""
    plan = _PLANS.get(id(body))
    if plan is None or plan.body is not body:
        if len(_PLANS) >= 32:
            _PLANS.clear()
        plan = _PLANS[id(body)] = _plan(body)
    return plan


def _plan(body: Body) -> Plan:
    steps = steps_for(body)
    parents = {step.parent for step in steps}
    kids = [s for s, seg in enumerate(body.segments) if seg.parent >= 0]
    return Plan(body, steps, leaves=frozenset(s.segment for s in steps if s.segment not in parents),
                root_at=np.array(body.root_at, dtype=np.float64)[:, None], unwrap=unwrap_plan(steps),
                children=np.array(kids, dtype=np.intp),
                parents=np.array([body.segments[s].parent for s in kids], dtype=np.intp),
                lengths=np.array([body.segments[s].length for s in kids], dtype=np.float64)[:, None])


def _judge(step: Step, walk: Walk) -> Judge | None:
    """How far outside their limits the step's judges land under each of its two branches.

    Both branches are judged in one pass, side by side along the frame axis: half the calls. Only
    `second` calls it, and only where the branches tie."""
    if not step.judges:
        return None
    frames = walk.origin.shape[-1]

    def judge(r1: np.ndarray, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if r1.shape[-1] != frames:  # no direction seen in any frame: the branches hold one frame
            r1, r2 = np.repeat(r1, frames, axis=-1), np.repeat(r2, frames, axis=-1)
        rows = np.concatenate([r1, r2], axis=-1)
        total = np.zeros(2 * frames)
        for c in step.judges:
            local = np.concatenate([walk.local(c.segment)] * 2, axis=-1)
            seen = np.concatenate([walk.seen[c.segment]] * 2)
            v = untransform(rows, local)
            v[2] -= step.length
            size = norm(v)
            ok = seen & (size > DEGENERATE)
            d = v / select(ok, size, 1.0)
            total += select(ok, excess(c, (hinge(c, d) if c.kind == HINGE else held(c, d)).angles), 0.0)
        return total[:frames], total[frames:]

    return judge


def length_warnings(body: Body, rows: np.ndarray, seen: np.ndarray, tolerance: float) -> tuple[LengthWarning, ...]:
    """The thesis's check: each observed distal point's distance from its observed proximal joint.
    Segments go as rows, as many at once as `blocks` allows: all of them for one frame."""
    plan = plan_for(body)
    out: list[LengthWarning] = []
    for part in blocks(len(plan.children), 3 * rows.shape[-1]):
        kids, parents, lengths = plan.children[part], plan.parents[part], plan.lengths[part]
        measured = norm((take(rows, kids) - take(rows, parents)).transpose(1, 0, 2))
        off = np.abs(measured - lengths)
        stray = take(seen, kids) & take(seen, parents) & (off > tolerance * lengths) & (off > SLACK)
        for k in np.flatnonzero(np.count_nonzero(stray, axis=1)):
            seg = body.segments[kids[k]]
            worst = int(np.argmax(np.where(stray[k], off[k], -1.0)))
            out.append(LengthWarning(seg.name, worst, float(measured[k, worst]), seg.length,
                                     int(np.count_nonzero(stray[k]))))
    return tuple(out)
