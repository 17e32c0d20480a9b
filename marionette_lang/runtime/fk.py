"""Forward kinematics (SPEC section 5), vectorised over frames.

`L_s = T(0, 0, length(parent)) @ Rz(z) @ Ry(y) @ Rx(x)`, `L_root = T(root at) @ R`,
`W_s = W_parent @ L_s`. The only Python loop is over joints (tens), each step a
few array operations over all frames; a wide tree (thousands of joints on few levels)
loops over its depths instead.

Layout: the transforms are (F, J, 4, 4) arrays, but `local_transforms` and
`world_transforms` keep them in memory as (4, 4, J, F), matrix element by element with
each joint's frames contiguous, and hand out (F, J, 4, 4) views. Composing one joint
over all frames then works on long contiguous rows, which is several times faster than
numpy's batched 4x4 `@` (bench row b); any (F, J, 4, 4) array is accepted.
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
    local = np.zeros((4, 4, skel.size, frames)).transpose(3, 2, 0, 1)  # see the layout note above
    local[..., :3, :3] = euler_matrices(angles)
    local[..., 2, 3] = skel.offsets
    local[:, 0, :3, 3] = root_at
    local[..., 3, 3] = 1.0
    return local


def world_transforms(skel: Skeleton, local: np.ndarray, placement: np.ndarray | None = None) -> np.ndarray:
    """(F, J, 4, 4) local -> world (or skeleton space when `placement` is None)."""
    frames, joints = local.shape[:2]
    root = local[:, 0] if placement is None else placement @ local[:, 0]
    src = local.transpose(2, 3, 1, 0)  # (4, 4, J, F): no copy when `local_transforms` made it
    if not (_affine(src) and (placement is None or _affine(placement[:, :, None, None]))):
        world = np.empty((frames, joints, 4, 4))
        world[:, 0] = root
        for j in range(1, joints):
            world[:, j] = world[:, skel.parents[j]] @ local[:, j]
        return world
    rows = src[:3]
    if rows.strides[-1] != rows.itemsize:  # frames not contiguous: one copy beats strided rows
        rows = np.ascontiguousarray(rows)
    out = np.empty((4, 4, joints, frames))
    out[:, :, 0] = root.transpose(1, 2, 0)
    levels = _levels(skel.parents) if joints > 64 else None
    if levels is not None and len(levels) * 4 < joints:  # a wide tree: compose each depth's joints together
        for kids, parents in levels:
            out[:3, :, kids] = np.einsum("acjf,cbjf->abjf", out[:3, :3, parents], rows[:, :, kids])
            out[:3, 3, kids] += out[:3, 3, parents]
        out[3, :3] = 0.0
        out[3, 3] = 1.0
        return out.transpose(3, 2, 0, 1)
    for j, p in enumerate(skel.parents.tolist()[1:], start=1):
        # Rows 0-2 of W_parent @ L_j for every frame at once. Both are affine (row 3 is 0 0 0 1),
        # so W[a, b] = sum_c W_parent[a, c] L_j[c, b] over c < 3, plus W_parent[a, 3] when b = 3.
        # One einsum over contiguous frames beats nine multiplies and six adds by about a third.
        np.einsum("acf,cbf->abf", out[:3, :3, p], rows[:, :, j], out=out[:3, :, j])
        out[:3, 3, j] += out[:3, 3, p]
    out[3, :3] = 0.0
    out[3, 3] = 1.0
    return out.transpose(3, 2, 0, 1)


def _levels(parents: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The joints below the root grouped by depth, each group with its parents, in depth order.
    A figure of thousands of segments on few levels then costs a few array operations, not one
    per joint (100,000 segments on the root took 1 s one by one)."""
    plist = parents.tolist()
    if any(p >= j for j, p in enumerate(plist[1:], start=1)):
        return None  # not parent-first: compose one by one
    depth = [0] * len(plist)
    for j in range(1, len(plist)):
        depth[j] = depth[plist[j]] + 1
    depths = np.asarray(depth[1:], dtype=np.int64)
    order = np.argsort(depths, kind="stable") + 1
    bounds = np.flatnonzero(np.diff(depths[order - 1])) + 1
    return [(kids, parents[kids]) for kids in np.split(order, bounds)]


def _affine(m: np.ndarray) -> bool:
    """Whether every matrix of a (4, 4, ...) stack has the bottom row 0 0 0 1."""
    return bool(np.all(m[3, :3] == 0.0) and np.all(m[3, 3] == 1.0))


def placement_matrix(at: tuple[float, float, float], facing: float) -> np.ndarray:
    """P = T(at) @ Rz(facing): the SkelRoot's transform."""
    from marionette_lang.runtime.rotations import rz

    out = rz(facing)
    out[:3, 3] = at
    return out
