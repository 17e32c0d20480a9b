"""A figure's animation as the arrays USD wants, computed once for all frames."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Figure
from marionette_lang.runtime.evaluate import rest_local
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.rotations import continuous, euler_quaternions
from marionette_lang.runtime.skeleton import Skeleton, skeleton


@dataclass(frozen=True)
class FigureArrays:
    skel: Skeleton
    rest_local: np.ndarray  # (J, 4, 4) column-vector matrices
    bind_world: np.ndarray  # (J, 4, 4) skeleton space
    translations: np.ndarray  # (F, J, 3) float32
    rotations: np.ndarray  # (F, J, 4) float32, x y z w
    scales: np.ndarray  # (J, 3) float16, every frame the same
    world: np.ndarray  # (F, J, 4, 4) skeleton space, float64: what the sticks (and a baked cloud) follow
    local_rotations: np.ndarray  # (F, J, 4) float64, x y z w, continuous: what the cloud's joint Xforms turn by


def figure_arrays(figure: Figure, frames: np.ndarray) -> FigureArrays:
    skel = skeleton(figure.body)
    seg_angles, root_at = sample_figure(figure, frames)
    count, size = len(frames), skel.size
    joints = skel.segment_joints
    # Written straight into float32; `+= 0` then turns -0.0 into 0.0, so the text output shows
    # no stray minus signs (cast first, then add: exactly the values of `astype(...) + 0`).
    translations = np.zeros((count, size, 3), dtype=np.float32)
    translations[:, :, 2] = skel.offsets
    translations[:, 0] = root_at
    translations += np.float32(0)
    # End joints do not rotate: their identity quaternions are continuous already, so only the
    # segments' rotations are computed and made continuous, then copied to the segments' joints.
    order = skel.segment_of[joints]
    quats = continuous(euler_quaternions(seg_angles if np.array_equal(order, np.arange(len(order)))
                                         else seg_angles[:, order]))
    local_rotations = np.zeros((count, size, 4))
    local_rotations[:, :, 3] = 1.0
    local_rotations[:, joints] = quats
    rotations = local_rotations.astype(np.float32)
    rotations += np.float32(0)
    rest = rest_local(figure, skel)
    bind = world_transforms(skel, rest[None])[0]
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, seg_angles), root_at), in_place=True)
    rest += 0.0  # -0.0 to 0.0 in place: these are large, and their copies were a tenth of this function
    bind += 0.0
    return FigureArrays(skel, rest, bind, translations, rotations,
                        np.ones((size, 3), dtype=np.float16), world, local_rotations)
