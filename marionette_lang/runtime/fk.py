"""Forward kinematics (SPEC section 5), vectorised over frames.

`L_s = T(0, 0, length(parent)) @ Rz(z) @ Ry(y) @ Rx(x)`, `L_root = T(root at) @ R`,
`W_s = W_parent @ L_s`. The only Python loop is over joints (tens), each step a
batched matrix product over all frames.
"""

from __future__ import annotations

import numpy as np

from marionette_lang.runtime.rotations import euler_matrices
from marionette_lang.runtime.skeleton import Skeleton


def joint_angles(skel: Skeleton, segment_angles: np.ndarray) -> np.ndarray:
    """(F, S, 3) segment angles -> (F, J, 3) joint angles (end joints do not rotate)."""
    out = np.zeros((*segment_angles.shape[:1], skel.size, 3))
    joints = skel.segment_joints
    out[:, joints] = segment_angles[:, skel.segment_of[joints]]
    return out


def local_transforms(skel: Skeleton, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    """(F, J, 3) joint angles and (F, 3) root translation -> (F, J, 4, 4) local transforms."""
    frames = angles.shape[0]
    local = np.zeros((frames, skel.size, 4, 4))
    local[..., :3, :3] = euler_matrices(angles)
    local[..., 2, 3] = skel.offsets
    local[:, 0, :3, 3] = root_at
    local[..., 3, 3] = 1.0
    return local


def world_transforms(skel: Skeleton, local: np.ndarray, placement: np.ndarray | None = None) -> np.ndarray:
    """(F, J, 4, 4) local -> world (or skeleton space when `placement` is None)."""
    world = np.empty_like(local)
    world[:, 0] = local[:, 0] if placement is None else placement @ local[:, 0]
    for j in range(1, skel.size):
        world[:, j] = world[:, skel.parents[j]] @ local[:, j]
    return world


def placement_matrix(at: tuple[float, float, float], facing: float) -> np.ndarray:
    """P = T(at) @ Rz(facing): the SkelRoot's transform."""
    from marionette_lang.runtime.rotations import rz

    out = rz(facing)
    out[:3, 3] = at
    return out
