"""Retargeting: a BVH's motion onto a declared class, as an angles take typed to it.

The BVH is read as `import bvh` reads it (its own class and angles), and its joints' world
positions and turns come from forward kinematics of that class. Each mapped segment of the target
then follows its source bone's direction, with its twist from the bone's turn since the BVH's
zero pose; that pose is aligned with the class's rest pose (a turn about +Z for the heading, and
per bone the smallest turn between the two directions). Target joints are laid out by walking the
target tree with the target's own lengths, and the whole-body fitter poses the class onto them,
so its limits and the knee lock hold. The root's travel is scaled by the ratio of leg lengths,
and where the source stood on a foot (low and slow) the figure is moved up or down so that foot's
sole is on z = 0. docs/interchange.md, "Retargeting", is the user's account.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.evaluate import joint_of_segment
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.runtime.solve.body_model import Limits
from marionette_lang.runtime.solve.whole_body import Markers, fit_markers

TWIST = 0.25  # weight of the off-axis marker that carries a segment's twist (its direction's markers weigh 1)
LOW, SLOW = 0.12, 0.5  # stance: the foot within LOW leg lengths of the floor, moving under SLOW leg lengths/s
SHORTEST = 0.05  # s: shorter stance or swing runs are noise, and are merged into their neighbours


@dataclass(frozen=True, eq=False)
class Posed:
    """Segment frames over frames: world rotations (F, S, 3, 3), proximal (F, S, 3) and distal (F, S, 3) ends."""

    rot: np.ndarray
    origin: np.ndarray
    distal: np.ndarray


@dataclass(frozen=True)
class Link:
    """A resolved bone: target segment index, and its source start and end as (segment index, end?)."""

    segment: int
    start: tuple[int, bool]
    end: tuple[int, bool]
    turn: int  # the source segment whose turn carries the bone's twist


@dataclass(frozen=True, eq=False)
class Retargeted:
    """The take's motion and what the report says about it."""

    angles: np.ndarray  # (F, S, 3) radians
    root_at: np.ndarray  # (F, 3) metres
    errors: dict[str, float]  # mapped segment -> median over frames of its direction's error, degrees
    feet: dict[str, tuple[int, float]]  # foot segment -> (stance frames, largest |sole height| in them, m)
    scale: float  # the root travel's scale: target leg length / source leg length
    stance: np.ndarray  # (F, feet) bool
    soles: np.ndarray  # (F, feet) the fitted feet's lowest points, m


def pose(body: Body, angles: np.ndarray, root_at: np.ndarray) -> Posed:
    """Forward kinematics of `body` (SPEC section 5), in the figure's own space."""
    skel = skeleton(body)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))
    at = world[:, joint_of_segment(skel)]
    rot, origin = at[..., :3, :3], at[..., :3, 3]
    lengths = np.array([s.length for s in body.segments])
    return Posed(rot, origin, origin + rot[..., :, 2] * lengths[:, None])


def rest_pose(body: Body) -> Posed:
    rest = np.array([[s.rest for s in body.segments]], dtype=np.float64)
    return pose(body, rest, np.array([body.root_at], dtype=np.float64))


def point(p: Posed, where: tuple[int, bool]) -> np.ndarray:
    seg, end = where
    return p.distal[:, seg] if end else p.origin[:, seg]


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the smallest rotations turning unit vectors `a` onto `b` (a half turn for opposites)."""
    a, b = np.broadcast_arrays(a, b)
    v, c = np.cross(a, b), (a * b).sum(axis=-1)
    opposite = c < -1.0 + 1e-9
    if opposite.any():  # about any axis across a: the one from a and whichever of x, y is least along it
        other = np.where(np.abs(a[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
        axis = unit(np.cross(a, other))
        half = 2 * axis[..., :, None] * axis[..., None, :] - np.eye(3)
    k = np.zeros((*v.shape, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    out = np.eye(3) + k + k @ k / np.maximum(1.0 + c, 1e-9)[..., None, None]
    return np.where(opposite[..., None, None], half, out) if opposite.any() else out


def yaw(angle: float) -> np.ndarray:
    """The standard right-handed turn about +Z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def heading(target: np.ndarray, source: np.ndarray) -> np.ndarray:
    """The turn about +Z that best carries the target's rest directions (B, 3) onto the source's zero-pose
    ones, in the horizontal plane (least squares): how the two skeletons face."""
    cross = float((target[:, 0] * source[:, 1] - target[:, 1] * source[:, 0]).sum())
    dot = float((target[:, :2] * source[:, :2]).sum())
    return yaw(math.atan2(cross, dot))


def retarget(source_body: Body, source_angles: np.ndarray, source_root: np.ndarray, body: Body,
             links: tuple[Link, ...], root: int, fps: float, limits: Limits | None = None) -> Retargeted:
    """Pose `body` after the source figure (its class, angles (F, S, 3) and root (F, 3)) along `links`;
    `root` is the source segment whose position and turn carry the figure's root. `limits` replaces the
    body's, as for `fit_markers` (a test asks what the class's ranges cost)."""
    src, zero = pose(source_body, source_angles, source_root), rest_pose(source_body)
    rest = rest_pose(body)
    count, segs = len(source_angles), body.segments
    mapped = {k.segment: k for k in links}
    direction = {k.segment: unit(point(src, k.end) - point(src, k.start)) for k in links}
    zero_dir = {k.segment: unit(point(zero, k.end) - point(zero, k.start))[0] for k in links}
    face = heading(np.array([rest.rot[0, s, :, 2] for s in mapped]), np.array([zero_dir[s] for s in mapped]))

    def delta(seg: int) -> np.ndarray:  # (F, 3, 3) the source segment's turn since the zero pose
        return src.rot[:, seg] @ zero.rot[0, seg].T

    feet, legs = _feet(body, rest, links)
    leg_target = sum(segs[s].length for s in legs)
    leg_source = sum(float(np.linalg.norm(point(zero, mapped[s].end) - point(zero, mapped[s].start))) for s in legs)
    scale = leg_target / leg_source if leg_source > 0 else 1.0
    floor = _floor(src, [mapped[f] for f in feet])
    stance = _stance(src, [mapped[f] for f in feet], floor, leg_source, fps)
    lift = np.array([0.0, 0.0, floor])
    at = (src.origin[:, root] - lift) * scale
    rot = np.empty((count, len(segs), 3, 3))
    origin, distal = np.empty((count, len(segs), 3)), np.empty((count, len(segs), 3))
    for s, seg in enumerate(segs):  # parents first: each joint hangs from its parent's distal end
        if seg.parent < 0:
            rot[:, s], origin[:, s] = delta(root) @ face @ rest.rot[0, s], at
        elif s in mapped:
            start = face @ rest.rot[0, s]
            turned = delta(mapped[s].turn) @ swing(start[:, 2], zero_dir[s]) @ start
            rot[:, s] = swing(turned[..., 2], direction[s]) @ turned
            origin[:, s] = distal[:, seg.parent]
        else:
            rot[:, s] = rot[:, seg.parent] @ (rest.rot[0, seg.parent].T @ rest.rot[0, s])
            origin[:, s] = distal[:, seg.parent]
        distal[:, s] = origin[:, s] + rot[:, s, :, 2] * seg.length
    walked = Posed(rot, origin, distal)
    shift = _contact(body, walked, feet, stance)
    origin[..., 2] += shift[:, None]
    distal[..., 2] += shift[:, None]
    markers, observed = _markers(body, walked, links)
    # Both feet down at different heights: each one's ankle and toe are asked to be on the ground
    # (the knee is not moved, so the leg bends to take up the difference).
    off = np.where(stance, _soles(body, walked, feet), 0.0)
    for i, f in enumerate(feet):
        on = np.isin(markers.segments, [f, segs[f].parent]) & (markers.offsets[:, 2] > 0)
        observed[:, on, 2] -= off[:, i, None]
    fit = fit_markers(body, markers, observed, limits=limits)
    root_at = fit.root_at.copy()
    root_at[:, 2] += _contact(body, pose(body, fit.angles, root_at), feet, stance)
    done = pose(body, fit.angles, root_at)
    errors = {}
    for s in mapped:
        got = unit(done.distal[:, s] - done.origin[:, s])
        cos = np.clip((got * direction[s]).sum(axis=-1), -1.0, 1.0)
        errors[segs[s].name] = float(np.degrees(np.median(np.arccos(cos))))
    soles = _soles(body, done, feet)
    report = {segs[f].name: (int(stance[:, i].sum()), float(np.abs(soles[stance[:, i], i]).max(initial=0.0)))
              for i, f in enumerate(feet)}
    return Retargeted(fit.angles, root_at, errors, report, scale, stance, soles)


def _feet(body: Body, rest: Posed, links: tuple[Link, ...]) -> tuple[list[int], list[int]]:
    """The feet (mapped segments with no mapped segment below them, whose distal end is within 2 cm of
    the lowest of those at rest) and the legs above the first (its mapped ancestors up to an unmapped one)."""
    mapped = {k.segment for k in links}
    parents = {body.segments[s].parent for s in mapped}
    leaves = [s for s in sorted(mapped) if s not in parents]
    z = {s: float(rest.distal[0, s, 2]) for s in leaves}
    low = min(z.values())
    feet = [s for s in leaves if z[s] < low + 0.02]
    legs, s = [], body.segments[feet[0]].parent
    while s >= 0 and s in mapped:
        legs.append(s)
        s = body.segments[s].parent
    return feet, legs


def _floor(src: Posed, feet: list[Link]) -> float:
    """The source's floor: the median over frames of its lowest foot point (a foot is down most of the time)."""
    low = np.min([np.minimum(point(src, k.start)[:, 2], point(src, k.end)[:, 2]) for k in feet], axis=0)
    return float(np.median(low))


def _stance(src: Posed, feet: list[Link], floor: float, leg: float, fps: float) -> np.ndarray:
    """(F, feet) where the source stood on each foot: low and slow, short runs merged away."""
    out = []
    shortest = max(1, round(SHORTEST * fps))
    for k in feet:
        a, b = point(src, k.start), point(src, k.end)
        low = np.minimum(a[:, 2], b[:, 2]) - floor < LOW * leg
        mid = (a + b) / 2
        speed = np.linalg.norm(np.gradient(mid, axis=0), axis=-1) * fps if len(mid) > 1 else np.zeros(len(mid))
        out.append(_merge(low & (speed < SLOW * leg), shortest))
    return np.stack(out, axis=1)


def _merge(flags: np.ndarray, shortest: int) -> np.ndarray:
    """Runs shorter than `shortest` frames flipped to their neighbours' value (inner runs only)."""
    flags = flags.copy()
    edges = np.flatnonzero(np.diff(flags.astype(np.int8))) + 1
    inner = np.r_[0, edges, len(flags)][1:-1]
    for start, end in itertools.pairwise(inner):
        if end - start < shortest:
            flags[start:end] = not flags[start]
    return flags


def _soles(body: Body, p: Posed, feet: list[int]) -> np.ndarray:
    """(F, feet) each foot's lowest point: its lower end less its radius (the sole of its capsule)."""
    return np.stack([np.minimum(p.origin[:, f, 2], p.distal[:, f, 2]) - body.segments[f].radius for f in feet],
                    axis=1)


def _contact(body: Body, walked: Posed, feet: list[int], stance: np.ndarray) -> np.ndarray:
    """(F,) the vertical shift that puts the standing feet's soles on z = 0: at each frame with a foot
    down, minus their mean height; in between, interpolated, so the figure does not jump."""
    soles = _soles(body, walked, feet)
    down = stance.any(axis=1)
    if not down.any():
        return np.zeros(len(soles))
    mean = (np.where(stance, soles, 0.0).sum(axis=1) / np.maximum(stance.sum(axis=1), 1))
    frames = np.arange(len(soles))
    return -np.interp(frames, frames[down], mean[down])


def _markers(body: Body, walked: Posed, links: tuple[Link, ...]) -> tuple[Markers, np.ndarray]:
    """Markers for the fitter and where they are seen: three on the root's axes, one at each mapped
    segment's distal joint, and one off the axis of each mapped segment that can twist."""
    size = max(body.stature or 1.7, 0.1) * 0.1
    segments: list[int] = [0, 0, 0]
    offsets: list[np.ndarray] = list(np.eye(3) * size)
    weights: list[float] = [1.0, 1.0, 1.0]
    parents = {body.segments[k.segment].parent for k in links}
    for k in links:
        seg = body.segments[k.segment]
        segments.append(k.segment)
        offsets.append(np.array([0.0, 0.0, seg.length]))
        weights.append(1.0)
        z = seg.limits[2]
        if k.segment not in parents and (z is None or z[1] > z[0]):  # a leaf's twist: nothing below shows it
            segments.append(k.segment)
            offsets.append(np.array([max(seg.radius, 0.2 * seg.length), 0.0, seg.length / 2]))
            weights.append(TWIST)
    off = np.array(offsets)
    seen = np.einsum("fmij,mj->fmi", walked.rot[:, segments], off) + walked.origin[:, segments]
    return Markers(np.array(segments), off, np.array(weights)), seen
