"""A figure evaluated for drawing: its transforms over frames, its cloud and its sticks.

Everything here is in skeleton space (the figure's own space); the placement
`T(at) Rz(facing)` takes it to the world, as the SkelRoot's transform does in USD.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Figure
from marionette_lang.runtime.cloud import Cloud, sample
from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import Skeleton, rest_angles, skeleton
from marionette_lang.runtime.sticks import stick_local, stick_segments


@dataclass(frozen=True)
class Posed:
    skel: Skeleton
    placement: np.ndarray  # (4, 4)
    transforms: np.ndarray  # (F, J, 4, 4) skeleton space
    bind: np.ndarray  # (J, 4, 4) skeleton-space rest transforms


def pose_figure(figure: Figure, frames: np.ndarray) -> Posed:
    skel = skeleton(figure.body)
    seg_angles, root_at = sample_figure(figure, frames)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, seg_angles), root_at))
    bind = world_transforms(skel, rest_local(figure, skel)[None])[0]
    return Posed(skel, placement_matrix(figure.at, figure.facing), world, bind)


def rest_local(figure: Figure, skel: Skeleton) -> np.ndarray:
    """(J, 4, 4) local transforms of the rest pose: USD's restTransforms, and the bind pose's parts."""
    rest = rest_angles(figure.body)[None]
    return local_transforms(skel, joint_angles(skel, rest), np.array([figure.body.root_at]))[0]


def joint_of_segment(skel: Skeleton) -> np.ndarray:
    """(S,) the joint index of each body segment."""
    out = np.empty(int(skel.segment_of.max()) + 1, dtype=np.int64)
    joints = skel.segment_joints
    out[skel.segment_of[joints]] = joints
    return out


def figure_cloud(figure: Figure, skel: Skeleton) -> tuple[Cloud, np.ndarray]:
    """The figure's cloud (segment frames) and each point's joint; the root gets no points."""
    style = figure.styles.cloud
    segs = figure.body.segments
    lengths = np.array([s.length for s in segs])
    radii = np.array([s.radius for s in segs])
    skip = np.array([s.parent < 0 for s in segs])
    cloud = sample(lengths, radii, style.points, style.seed, style.bones, np.array(style.bone),
                   np.array(style.flesh), skip)
    return cloud, joint_of_segment(skel)[cloud.segment]


def figure_sticks(figure: Figure, skel: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """(S, 2, 3) stick ends in their segment frames and (S,) their joints."""
    style = figure.styles.stick
    segs = stick_segments(figure.body, style.handless, style.footless)
    return stick_local(figure.body, segs), joint_of_segment(skel)[segs]
