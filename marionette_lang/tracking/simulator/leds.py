"""LEDs on a body, as sewn on the garment: groups around joints, and which camera sees which LED.

Each group sits on the surface of one segment, at its distal joint, at the segment's radius, spread
evenly around the axis so the group's mean is the joint itself: the tracker language binds a group
to its segment as one virtual point (`led 1 2 3 -> left_forearm`). Visibility follows the hardware:
an LED radiates into a 120-degree cone, and the body's own segments (capsules of their radius) hide
it. Everything is vectorised over frames x LEDs (x segments for occlusion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body, Tracker
from marionette_lang.runtime.skeleton import skeleton

# std.human's segments whose distal joint carries a group: shoulders, elbows, wrists, knuckles, hips,
# knees, ankles, toes, the top of the head, the two spine joints (the small of the back and the base
# of the neck, so the trunk's bend is seen) and a belt at the center hip. Not the neck: its distal
# joint lies inside the thorax's capsule, so LEDs there could never be seen.
HUMAN_SEGMENTS = (
    "left_clavicle", "left_arm", "left_forearm", "left_hand", "right_clavicle", "right_arm", "right_forearm",
    "right_hand", "left_hip", "left_thigh", "left_leg", "left_foot", "right_hip", "right_thigh", "right_leg",
    "right_foot", "head", "spine_lumbar", "spine_thoracic", "center_hip",
)
PER_GROUP = 3  # LEDs in a group: three 120 degrees apart leave no direction around the limb unlit
HALF_ANGLE = np.radians(60.0)  # the LED's 120-degree radiation cone
SKIN = 1e-3  # metres: a line of sight starts this far off the surface, and capsules shrink by it
CHUNK = 64  # frames per occlusion batch: keeps (C, chunk, L, S) temporaries small


@dataclass(frozen=True, eq=False)
class Garment:
    """LEDs in group order; `segment` (N,) each LED's segment index, `angle` (N,) its place around the
    axis (radians), `groups` the segment index of each group, `ids` (N,) the protocol id each LED is
    sent as (None: 0..N-1)."""

    groups: np.ndarray  # (G,) segment index
    segment: np.ndarray  # (N,) segment index of each LED
    group: np.ndarray  # (N,) group index of each LED
    angle: np.ndarray  # (N,) radians around the segment's axis, measured from its local x
    ids: np.ndarray | None = None  # (N,) protocol ids, distinct, 0..127

    @property
    def size(self) -> int:
        return len(self.segment)

    @property
    def led_ids(self) -> np.ndarray:
        return np.arange(self.size, dtype=np.int64) if self.ids is None else self.ids


def garment(body: Body, segments: tuple[str, ...] | None = None, per_group: int = PER_GROUP) -> Garment:
    """Groups on the named segments (default: std.human's when the body has them all, else every
    segment of non-zero length). The k-th LED of n sits at 2 pi k / n from the segment's local +x."""
    if not 2 <= per_group <= 3:
        raise ValueError("a group has 2 or 3 LEDs")
    names = set(body.names)
    human = all(n in names for n in HUMAN_SEGMENTS)  # std.human or a class extending it
    chosen = segments or (HUMAN_SEGMENTS if human else tuple(s.name for s in body.segments if s.length > 0))
    groups = np.array([body.index(n) for n in chosen], dtype=np.int64)
    if len(groups) * per_group > 128:
        raise ValueError(f"{len(groups) * per_group} LEDs do not fit the protocol's 128 ids")
    angle = np.tile(2 * np.pi * np.arange(per_group) / per_group, len(groups))  # tracking.solving.groups' convention
    return Garment(groups, np.repeat(groups, per_group), np.repeat(np.arange(len(groups)), per_group), angle)


def worn(tracker: Tracker, body: Body) -> Garment:
    """The garment a tracker declares, on a figure's body (`simulate --tracker`): each `led` line a group
    on its segment, its LEDs sent with the ids written there, the k-th of n at 2 pi k / n (the convention
    the solver assumes, docs/solving-takes.md)."""
    groups = tracker.groups
    ids = [i for g in groups for i in g.ids]
    if len(ids) > 128:
        raise ValueError(f"tracker `{tracker.name}` binds {len(ids)} LEDs; the protocol carries at most 128")
    single = next((g for g in groups if len(g.ids) < 2), None)
    if single is not None:
        raise ValueError(f"tracker `{tracker.name}`: `led {single.ids[0]} -> {body.names[single.segment]}` is a "
                         "group of one LED, which the solver takes to be on the joint itself; the simulator "
                         "sews LEDs on the limb's surface, so give each group 2 or more")
    count = [len(g.ids) for g in groups]
    at = np.array([g.segment for g in groups], dtype=np.int64)
    angle = np.concatenate([2 * np.pi * np.arange(n) / n for n in count]) if groups else np.zeros(0)
    return Garment(at, np.repeat(at, count), np.repeat(np.arange(len(groups)), count), angle,
                   np.array(ids, dtype=np.int64))


def segment_ends(body: Body, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, S, 3) proximal and distal ends of every segment from (F, J, 4, 4) world transforms: a
    segment runs along its joint's local +Z for its length."""
    skel = skeleton(body)
    joints = skel.segment_joints[np.argsort(skel.segment_of[skel.segment_joints])]
    frames = world[:, joints]
    start = frames[..., :3, 3]
    return start, start + frames[..., :3, 2] * skel.lengths[:, None]


def led_positions(body: Body, world: np.ndarray, wear: Garment | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(F, N, 3) LED positions and (F, N, 3) unit outward normals from (F, J, 4, 4) world transforms."""
    wear = wear or garment(body)
    skel = skeleton(body)
    joints = skel.segment_joints[np.argsort(skel.segment_of[skel.segment_joints])]
    frames = world[:, joints[wear.segment]]  # (F, N, 4, 4)
    radius = np.array([s.radius for s in body.segments])[wear.segment]
    distal = frames[..., :3, 3] + frames[..., :3, 2] * skel.lengths[wear.segment][:, None]
    normal = frames[..., :3, 0] * np.cos(wear.angle)[:, None] + frames[..., :3, 1] * np.sin(wear.angle)[:, None]
    return distal + normal * radius[:, None], normal


def facing(points: np.ndarray, normals: np.ndarray, eyes: np.ndarray) -> np.ndarray:
    """(C, F, N) whether each LED's radiation cone reaches camera c (lens centres `eyes` (C, 3))."""
    to_eye = eyes[:, None, None, :] - points[None]
    cos = (to_eye * normals[None]).sum(-1) / np.linalg.norm(to_eye, axis=-1)
    return cos >= np.cos(HALF_ANGLE)


def occluded(body: Body, world: np.ndarray, points: np.ndarray, eyes: np.ndarray, wear: Garment) -> np.ndarray:
    """(C, F, N) whether a body segment other than the LED's own (or one starting at the LED's joint)
    crosses the line of sight from the LED to camera c. Segments are capsules of their radius."""
    start, end = segment_ends(body, world)
    radius = np.array([s.radius for s in body.segments]) - SKIN
    parents = np.array([s.parent for s in body.segments])
    own = np.arange(len(parents))[None, :] == wear.segment[:, None]
    own |= parents[None, :] == wear.segment[:, None]  # the next segment starts at this LED's joint
    return crossed(points, eyes, start, end, radius, own)


def hidden_by(body: Body, world: np.ndarray, points: np.ndarray, eyes: np.ndarray) -> np.ndarray:
    """(C, F, N) whether another figure's body (`body` posed by `world`) crosses each LED's line of sight
    to camera c: performers sharing the rig hide each other's LEDs (issue 16)."""
    start, end = segment_ends(body, world)
    return crossed(points, eyes, start, end, np.array([s.radius for s in body.segments]) - SKIN)


def crossed(points: np.ndarray, eyes: np.ndarray, start: np.ndarray, end: np.ndarray, radius: np.ndarray,
            own: np.ndarray | None = None) -> np.ndarray:
    """(C, F, N) whether a capsule (F, S) from `start` to `end` of `radius` (S,) crosses the line of sight
    from LED n to camera c, leaving out the capsules `own` (N, S) marks, in batches of CHUNK frames."""
    out = np.empty((len(eyes), *points.shape[:2]), dtype=bool)
    for lo in range(0, len(points), CHUNK):
        part = slice(lo, lo + CHUNK)
        p, a, b = points[part][None, :, :, None], start[part][None, :, None], end[part][None, :, None]
        eye = eyes[:, None, None, None, :]
        sight = eye - p
        p = p + sight * (SKIN / np.linalg.norm(sight, axis=-1, keepdims=True))
        dist = segment_distance(p, eye, a, b)  # (C, f, N, S)
        near = dist < radius
        out[:, part] = (near if own is None else near & ~own).any(-1)
    return out


def visible(body: Body, world: np.ndarray, eyes: np.ndarray, wear: Garment | None = None,
            occlusion: bool = True) -> np.ndarray:
    """(C, F, N): LED n seen by camera c at frame f. With `occlusion`, only inside its cone and unhidden
    by the body; without, every LED (the ideal garment that the tracker's accuracy is judged on)."""
    wear = wear or garment(body)
    points, normals = led_positions(body, world, wear)
    if not occlusion:
        return np.ones((len(eyes), *points.shape[:2]), dtype=bool)
    return facing(points, normals, eyes) & ~occluded(body, world, points, eyes, wear)


def segment_distance(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Closest distance between segments p0-p1 and q0-q1, broadcast over leading axes (Ericson's
    clamped closed form; a zero-length q is a point)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = (d1 * d1).sum(-1), (d2 * d2).sum(-1)
    b, c, f = (d1 * d2).sum(-1), (d1 * r).sum(-1), (d2 * r).sum(-1)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12 * a * np.maximum(e, 1e-12), np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = np.where(e > 1e-12, (b * s + f) / e, 0.0)
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
        s = np.where(e > 1e-12, s, np.clip(-c / a, 0, 1))  # a point: the nearest place on p0-p1
    t = np.clip(t, 0, 1)
    gap = r + d1 * s[..., None] - d2 * t[..., None]
    return np.sqrt((gap * gap).sum(-1))
