"""LED groups to virtual points: `led 1 2 3 -> left_forearm` becomes one point, the wrist.

The LEDs of a group are sewn evenly around their segment at its distal joint, at the segment's
radius (docs/tracker-protocol.md, "The garment"): the k-th of n listed sits at 2 pi k / n around
the segment's local +z, from its local +x. When every LED of a group is seen their mean is the
joint. A camera sees an LED only inside its 120-degree radiation cone, so usually only one or two
are seen, and their mean lies up to a radius off the joint, towards the cameras. Once a pose is
known (a first solve), each seen LED gives the joint directly: the LED minus its offset, turned
by its segment's world rotation. Each pass of that refinement shrinks the error by about the
ratio of radius to bone length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body, Tracker
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import Skeleton, skeleton


@dataclass(frozen=True, eq=False)
class Layout:
    """Every bound LED: its id, its group, its segment and its offset in the segment's joint frame."""

    ids: np.ndarray  # (N,) protocol ids
    group: np.ndarray  # (N,) group index
    segments: np.ndarray  # (G,) segment index of each group
    offset: np.ndarray  # (N, 3) metres, in the segment's joint frame, from the distal joint

    @property
    def size(self) -> int:
        return len(self.segments)


def layout(tracker: Tracker, body: Body) -> Layout:
    """The garment as the tracker declares it, with the body's radii."""
    ids, group, offsets = [], [], []
    for g, grp in enumerate(tracker.groups):
        radius = body.segments[grp.segment].radius
        n = len(grp.ids)
        for k, led in enumerate(grp.ids):
            angle = 2 * np.pi * k / n
            ids.append(led)
            group.append(g)
            offsets.append((radius * np.cos(angle), radius * np.sin(angle), 0.0) if n > 1 else (0.0, 0.0, 0.0))
    return Layout(np.array(ids, dtype=np.int64), np.array(group, dtype=np.int64),
                  np.array([grp.segment for grp in tracker.groups], dtype=np.int64),
                  np.array(offsets, dtype=np.float64).reshape(-1, 3))


def group_points(leds: np.ndarray, wear: Layout, offsets: np.ndarray | None = None) -> np.ndarray:
    """(F, G, 3) one point per group from (F, 128, 3) triangulated LEDs (NaN unseen): the mean of the
    seen LEDs, each first moved by minus its world offset (F, N, 3) when one is given."""
    pts = leds[:, wear.ids]
    if offsets is not None:
        pts = pts - offsets
    seen = np.isfinite(pts).all(-1)
    total = np.zeros((len(leds), wear.size, 3))
    count = np.zeros((len(leds), wear.size))
    np.add.at(total, (slice(None), wear.group), np.where(seen[..., None], pts, 0.0))
    np.add.at(count, (slice(None), wear.group), seen)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count[..., None] > 0, total / count[..., None], np.nan)


def pose(body: Body, angles: np.ndarray, root_at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, S, 3, 3) each segment's world rotation and (F, S, 3) its distal point, for angles (F, S, 3)."""
    skel, joints = _skeleton(body)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))
    frames = world[:, joints]
    return frames[..., :3, :3], frames[..., :3, 3] + frames[..., :3, 2] * skel.lengths[:, None]


_SKELETONS: dict[int, tuple[Body, Skeleton, np.ndarray]] = {}


def _skeleton(body: Body) -> tuple[Skeleton, np.ndarray]:
    """The body's skeleton and each segment's joint in it, kept by identity (the body is held, so its id
    is not reused): the live solver poses one frame at a time, and rebuilding these was a third of it."""
    kept = _SKELETONS.get(id(body))
    if kept is None or kept[0] is not body:
        if len(_SKELETONS) >= 32:
            _SKELETONS.clear()
        skel = skeleton(body)
        joints = skel.segment_joints
        kept = _SKELETONS[id(body)] = (body, skel, joints[np.argsort(skel.segment_of[joints])])
    return kept[1], kept[2]


def world_offsets(turns: np.ndarray, wear: Layout) -> np.ndarray:
    """(F, N, 3) each LED's offset from its joint in world axes, from segment rotations (F, S, 3, 3)."""
    return np.einsum("fnij,nj->fni", turns[:, wear.segments[wear.group]], wear.offset)


def facing_offsets(leds: np.ndarray, wear: Layout, radius: np.ndarray, eyes: np.ndarray) -> np.ndarray:
    """(F, N, 3) a first guess at each LED's offset before any pose is known: a seen LED faces the
    cameras, so it sits about a radius from its joint towards their midpoint, level (limbs are
    mostly upright)."""
    towards = eyes.mean(0) - leds[:, wear.ids]
    towards[..., 2] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = towards / np.linalg.norm(towards, axis=-1, keepdims=True)
    single = np.bincount(wear.group, minlength=wear.size)[wear.group] > 1
    return unit * (radius[wear.segments[wear.group]] * single)[:, None]
