"""A sparse garment fitted as one body: the whole-body solver where the per-segment solve would guess.

The per-segment solve (runtime.solve) walks the tree from each segment's distal point, so a segment
without one keeps its rest angles and everything below it is measured from a guessed joint. That
is exact when every segment it needs has a point, and the pipeline keeps it there. A garment is
sparse when one does not: a spine with no groups under marked clavicles, an elbow nobody marked
between shoulder and wrist. Then every
LED is a marker where the garment sews it, on its segment's circle at the distal joint, and
`fit_markers` finds every angle at once, the unmarked joints included (docs/whole-body-solver.md).

One marker per LED rather than per group: an LED's place around its limb shows the limb's twist,
which a group's one point cannot. On the sparse garment's walk (tests/test_sparse_garment.py),
group points as markers leave the pelvis's tilt about the hip line and the elbow's swing about
the shoulder-wrist line unseen (9.4 mm joint position RMS, with the derived center hip kept);
LEDs as markers give 0.4 mm. A derived point (an approximation, docs/solving-takes.md) is then left
out: the hip groups' LEDs place the center hip exactly, and the derived one, 18 mm off on the
walk, only pulls it away (9.8 mm joint position RMS at weight 1, 1.3 mm at 0.1, 0.4 mm dropped).
"""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import Body, Tracker
from marionette_lang.runtime.solve.whole_body import Markers, fit_markers
from marionette_lang.tracking.solving.filters import lowpass_offline
from marionette_lang.tracking.solving.groups import Layout, pose

_HELD = 1e-12  # radians: a limit range this narrow holds its axis, as the solvers read it


def sparse(tracker: Tracker, body: Body) -> tuple[str, ...]:
    """Why the per-segment solve would guess on this garment, one reason each; empty when it has a point
    for every segment it needs.

    A segment is needed when it has length, an axis that can move and a marked segment below it. A
    derived point counts as a mark: the per-segment solve takes it as given, and the live solver
    does the same, so a garment whose only gap is a derived point (a suit without a belt) keeps
    the per-segment solve offline as live. A needed segment whose distal joint lies inside its
    parent's capsule at rest (std.human's neck, inside the thorax) can carry no LED a camera sees,
    so no garment marks it, and it does not make one sparse: both solvers hold it where it rests."""
    marked = {g.segment for g in tracker.groups} | {d.segment for d in tracker.derived}
    reasons = []
    below = set()  # segments with a marked segment at or below them
    for s in marked:
        while s >= 0 and s not in below:
            below.add(s)
            s = body.segments[s].parent
    if not _root_placed(body, marked):
        reasons.append(f"no group places `{body.names[0]}`")
    turns, distal = pose(body, np.array([s.rest for s in body.segments])[None], np.array(body.root_at, float)[None])
    for s, seg in enumerate(body.segments):
        if s in marked or s not in below or seg.length == 0 or seg.parent < 0:
            continue
        if all(r is not None and r[1] - r[0] <= _HELD for r in seg.limits):
            continue  # a fixed link: its angles are its limits
        p = body.segments[seg.parent]
        top = distal[0, seg.parent] - turns[0, seg.parent, :, 2] * p.length  # the parent's proximal joint
        if _distance(distal[0, s], top, distal[0, seg.parent]) < p.radius:
            continue
        reasons.append(f"`{seg.name}` has no group")
    return tuple(reasons)


def partial(tracker: Tracker, body: Body) -> bool:
    """A garment of part of the body (issue 16): no group places the root. Its take drives only the
    segments it binds, so the per-segment solve measures them from the rest of the body at rest, as
    the layers below will move it (docs/solving-takes.md, "A take of part of the body")."""
    return not _root_placed(body, {g.segment for g in tracker.groups} | {d.segment for d in tracker.derived})


def _root_placed(body: Body, marked: set[int]) -> bool:
    """The per-segment solve takes the root's place from a group on the root or on a zero-length
    segment that shares its origin (std.human's center hip belt)."""
    if 0 in marked:
        return True
    return any(_at_root(body, s) for s in marked)


def _at_root(body: Body, s: int) -> bool:
    while s > 0 and body.segments[s].length == 0:
        s = body.segments[s].parent
    return s == 0


def _distance(point: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """From `point` to the line segment a-b (a capsule's axis)."""
    ab = b - a
    t = float(np.clip((point - a) @ ab / max(float(ab @ ab), 1e-24), 0.0, 1.0))
    return float(np.linalg.norm(point - (a + t * ab)))


def led_markers(wear: Layout, body: Body) -> Markers:
    """One marker per bound LED, in `wear`'s order: on the circle of its segment's radius at the distal
    joint, so `groups.layout`'s offset plus `length` along the segment's own z (`groups.pose`)."""
    segments = wear.segments[wear.group]
    lengths = np.array([body.segments[s].length for s in segments], dtype=np.float64)
    return Markers(segments, wear.offset + lengths[:, None] * np.array([0.0, 0.0, 1.0]), np.ones(len(segments)),
                   tuple(f"led {i}" for i in wear.ids))


def fit_garment(tracker: Tracker, wear: Layout, body: Body, leds: np.ndarray, rate: float, *,
                hidden: np.ndarray | None = None,
                initial: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Angles (F, S, 3) and root translations (F, 3) fitted to (F, 128, 3) triangulated LEDs, NaN where
    unseen (unseen LEDs drop out of their frames), low-passed as the tracker's `filter lowpass` says.

    `hidden` (F, G, 3) stands in for groups none of whose LEDs was seen: a point per group at its
    distal joint (the gap filler's, from history and anatomy), NaN where the group was seen. Without
    it a hidden limb holds its last pose. `initial` starts the first frame (S, 3 angles, 3 root);
    by default the rest pose is set on the LEDs rigid to the root (the hips')."""
    seen = leds[:, wear.ids]
    if tracker.lowpass is not None:
        seen = lowpass_offline(seen, rate, min(tracker.lowpass, 0.45 * rate))
    markers = led_markers(wear, body)
    if hidden is not None:
        lengths = np.array([body.segments[s].length for s in wear.segments], dtype=np.float64)
        markers = Markers(np.concatenate([markers.segments, wear.segments]),
                          np.concatenate([markers.offsets, lengths[:, None] * np.array([0.0, 0.0, 1.0])]),
                          np.ones(len(markers) + wear.size),
                          markers.names + tuple(body.names[s] for s in wear.segments))
        seen = np.concatenate([seen, hidden], axis=1)
    fit = fit_markers(body, markers, seen, initial=initial)
    return fit.angles, fit.root_at
