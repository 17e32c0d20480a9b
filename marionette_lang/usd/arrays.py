"""A figure's animation as the arrays USD wants, computed once for all frames."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.compiler.ir import Figure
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


def rest_local(figure: Figure, skel: Skeleton) -> np.ndarray:
    rest = np.array([[s.rest for s in figure.body.segments]])
    root = np.array([figure.body.root_at])
    return local_transforms(skel, joint_angles(skel, rest), root)[0]


def figure_arrays(figure: Figure, frames: np.ndarray) -> FigureArrays:
    skel = skeleton(figure.body)
    seg_angles, root_at = sample_figure(figure, frames)
    angles = joint_angles(skel, seg_angles)
    translations = np.broadcast_to(np.stack([np.zeros(skel.size), np.zeros(skel.size), skel.offsets], -1),
                                   (len(frames), skel.size, 3)).copy()
    translations[:, 0] = root_at
    rotations = continuous(euler_quaternions(angles))
    rest = rest_local(figure, skel)
    bind = world_transforms(skel, rest[None])[0]
    # `+ 0.0` turns -0.0 into 0.0, so the text output shows no stray minus signs.
    return FigureArrays(skel, rest + 0.0, bind + 0.0, translations.astype(np.float32) + np.float32(0),
                        rotations.astype(np.float32) + np.float32(0),
                        np.ones((skel.size, 3), dtype=np.float16))
