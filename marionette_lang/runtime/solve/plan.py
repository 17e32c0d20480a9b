"""The solver's plan: what observes each segment's orientation, decided once from the body.

A segment's distal point fixes only its direction; its twist is observed when points rigidly
attached to it span a second direction (fixed-link descendants, whose three axes are locked) or
when a hinge child (two axes locked) can only reach its point at one twist. Locked axes decide
the twist otherwise, and a free segment with no such witness keeps the thesis's z = 0.
`solve.py` walks these steps; the bench's per-frame reference walks the same ones.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from marionette_lang.core.ir import Body, Segment
from marionette_lang.runtime.rotations import euler_matrices

FIXED = "fixed"  # all three axes locked: a fixed link, it takes its locked angles
HINGE = "hinge"  # two axes locked: the third follows the direction
HELD = "held"  # one axis held (a locked one, or z = 0 for a free segment): x, y or y, z from the direction
ORIENTED = "oriented"  # free, and its whole rotation is observed
REST = "rest"  # nothing observes it: it keeps its rest angles
_LOCK_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class Hinge:
    """A hinge child whose axis lies across its parent, so its point pins the parent's twist.

    The child's direction `u` (a unit vector in the parent's frame) satisfies `u . normal == offset`
    for every value of its free angle.
    """

    child: int
    step: Step  # the child's own step (its limits choose between the two twists that fit)
    normal: np.ndarray  # (3,) in the parent's frame, perpendicular to the parent's z
    offset: float
    weight: float  # the child's length squared: its vote counts like a point at its distal end


@dataclass(frozen=True, eq=False)
class Step:
    segment: int
    parent: int  # -1 for the root
    kind: str
    length: float
    offset: float  # the parent's length: the proximal joint sits at (0, 0, offset) of the parent
    rest: np.ndarray  # (3,)
    lo: np.ndarray  # (3,) limits, -inf where unbounded
    hi: np.ndarray  # (3,) +inf where unbounded
    lock: tuple[int, int, float] | None  # (axis, condition axis, threshold): `lock AXIS unless COND > T`
    held: int = -1  # HELD: the axis held; HINGE: the free axis
    value: float = 0.0  # HELD: the held angle
    rigid: tuple[int, ...] = ()  # ORIENTED: points rigidly attached (not its own distal point)
    vectors: np.ndarray | None = None  # (K, 3) where those points sit in the segment's frame
    hinges: tuple[Hinge, ...] = ()  # ORIENTED with a length: hinge children that pin the twist
    ambiguous: bool = False  # HELD: both branches, different rotations, can lie inside the limits
    judges: tuple[Step, ...] = ()  # an ambiguous HELD step's children, asked to break its ties

    @cached_property
    def locked(self) -> np.ndarray:
        return np.isfinite(self.lo) & (np.abs(self.hi - self.lo) <= _LOCK_EPS)

    @cached_property
    def bounds(self) -> tuple[tuple[int, float, float], ...]:
        """(axis, lo, hi - lo) of each bounded axis, as Python floats."""
        return tuple((a, float(self.lo[a]), float(self.hi[a] - self.lo[a])) for a in range(3)
                     if np.isfinite(self.lo[a]))


def plan(body: Body) -> tuple[Step, ...]:
    """One step per segment, in body order (parents first)."""
    segs = body.segments
    children: list[list[int]] = [[] for _ in segs]
    for i, seg in enumerate(segs):
        if seg.parent >= 0:
            children[seg.parent].append(i)
    base = [_base(i, seg, segs) for i, seg in enumerate(segs)]
    steps = [_classify(b, children[b.segment], base) for b in base]
    # A zero-length chain shares one origin: the topmost free link of it carries the observed
    # orientation (std.human's root, not center_hip), the others keep their rest angles.
    for i in reversed(range(len(steps))):
        s = steps[i]
        if s.kind != REST or s.length > 0 or s.locked.any():
            continue
        donor = next((c for c in children[i] if steps[c].kind == ORIENTED and steps[c].length == 0
                      and not steps[c].hinges), None)
        if donor is None:
            continue
        d = steps[donor]
        assert d.vectors is not None
        turned = d.vectors @ euler_matrices(d.rest).T
        steps[i] = replace(s, kind=ORIENTED, rigid=d.rigid, vectors=turned)
        steps[donor] = replace(d, kind=REST, rigid=(), vectors=None)
    return tuple(steps)


def _base(i: int, seg: Segment, segs: tuple[Segment, ...]) -> Step:
    lo = np.array([-np.inf if lim is None else lim[0] for lim in seg.limits])
    hi = np.array([np.inf if lim is None else lim[1] for lim in seg.limits])
    lock = None if seg.lock is None else (seg.lock.axis, seg.lock.cond_axis, seg.lock.threshold)
    offset = 0.0 if seg.parent < 0 else segs[seg.parent].length
    return Step(i, seg.parent, REST, seg.length, offset, np.array(seg.rest, dtype=float), lo, hi, lock)


def _classify(s: Step, kids: list[int], base: list[Step]) -> Step:
    locked = s.locked
    count = int(locked.sum())
    if count == 3:
        return replace(s, kind=FIXED)
    if s.length <= 0:
        if count:
            return s
        rigid, vectors = _rigid(s, kids, base)
        return replace(s, kind=ORIENTED, rigid=rigid, vectors=vectors) if _spans(vectors) else s
    if count == 2:
        return replace(s, kind=HINGE, held=int(np.flatnonzero(~locked)[0]))
    if count == 1:
        axis = int(np.flatnonzero(locked)[0])
        return replace(s, kind=HELD, held=axis, value=float(s.lo[axis]))
    rigid, vectors = _rigid(s, kids, base)
    hinges = tuple(h for c in kids if (h := _hinge(base[c])) is not None)
    own = np.array([[0.0, 0.0, s.length]])
    witnesses = np.concatenate([own, vectors, *[h.normal[None] for h in hinges]])
    if _spans(witnesses):
        return replace(s, kind=ORIENTED, rigid=rigid, vectors=vectors, hinges=hinges)
    return replace(s, kind=HELD, held=2, value=0.0)


def _rigid(s: Step, kids: list[int], base: list[Step]) -> tuple[tuple[int, ...], np.ndarray]:
    """Distal points of fixed-link descendants, placed in `s`'s frame (from its proximal joint)."""
    found: list[int] = []
    places: list[np.ndarray] = []
    todo = [(c, np.array([0.0, 0.0, s.length]), np.eye(3)) for c in kids]
    by_parent: dict[int, list[int]] = {}
    for b in base:
        by_parent.setdefault(b.parent, []).append(b.segment)
    while todo:
        c, origin, frame = todo.pop(0)
        step = base[c]
        if int(step.locked.sum()) != 3:
            continue
        turn = frame @ euler_matrices(step.lo)
        end = origin + turn @ np.array([0.0, 0.0, step.length])
        if np.linalg.norm(end) > 1e-9:
            found.append(c)
            places.append(end)
        todo += [(g, end, turn) for g in by_parent.get(c, [])]
    return tuple(found), np.array(places).reshape(-1, 3)


def _hinge(c: Step) -> Hinge | None:
    """The pinning constraint of a hinge child whose free axis is x or y and lies across its parent."""
    locked = c.locked
    if int(locked.sum()) != 2 or c.length <= 0 or (locked[0] and locked[1]):
        return None
    x0, y0, z0 = c.lo  # the free axis's entry is unused below
    if not locked[0]:  # x free: the direction stays in the plane normal to Rz(z0) Ry(y0) e_x
        normal = euler_matrices(np.array([0.0, y0, z0])) @ np.array([1.0, 0.0, 0.0])
        offset = 0.0
    else:  # y free: the direction keeps its component along Rz(z0) e_y
        normal = euler_matrices(np.array([0.0, 0.0, z0])) @ np.array([0.0, 1.0, 0.0])
        offset = float(np.sin(x0))
    if abs(normal[2]) > 1e-9:
        return None
    free = int(np.flatnonzero(~locked)[0])
    return Hinge(c.segment, replace(c, kind=HINGE, held=free), normal, offset, c.length**2)


def _spans(vectors: np.ndarray) -> bool:
    """Whether the vectors span at least two directions."""
    if len(vectors) < 2:
        return False
    units = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
    return bool(np.linalg.svd(units, compute_uv=False)[1] > 1e-6)
