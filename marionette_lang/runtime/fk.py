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

from marionette_lang.runtime.rotations import euler_entries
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
    local = np.zeros((4, 4, skel.size, frames))  # see the layout note above
    rows = np.ascontiguousarray(angles.transpose(2, 1, 0))  # (3, J, F): each entry a contiguous store
    for k, entry in enumerate(euler_entries(rows[0], rows[1], rows[2])):
        local[k // 3, k % 3] = entry
    local[2, 3] = skel.offsets[:, None]
    local[:3, 3, 0] = np.broadcast_to(root_at, (frames, 3)).T
    local[3, 3] = 1.0
    return local.transpose(3, 2, 0, 1)


def world_transforms(skel: Skeleton, local: np.ndarray, placement: np.ndarray | None = None, *,
                     in_place: bool = False) -> np.ndarray:
    """(F, J, 4, 4) local -> world (or skeleton space when `placement` is None). With `in_place`, a
    wide tree's world transforms may be written over `local`, which the caller no longer needs: a
    second array of its size (50 MB for 200,000 joints and two frames) costs more to allocate and
    touch than to compute."""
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
    levels = _levels(skel.parents) if joints > 64 else None
    if levels is not None and len(levels) * 4 < joints:  # a wide tree: compose each depth's joints together
        rows = np.ascontiguousarray(rows)
        # Over `local` itself when allowed (then `rows` is its top): a chunk reads its joints' rows
        # before it writes their world transforms, and their parents' were written at a lesser depth.
        out = src if in_place and placement is None and src.flags.c_contiguous else np.empty((4, 4, joints, frames))
        out[:, :, 0] = root.transpose(1, 2, 0)
        return _by_levels(out, rows, levels).transpose(3, 2, 0, 1)
    out = np.empty((4, 4, joints, frames))
    out[:, :, 0] = root.transpose(1, 2, 0)
    for j, p in enumerate(skel.parents.tolist()[1:], start=1):
        # Rows 0-2 of W_parent @ L_j for every frame at once. Both are affine (row 3 is 0 0 0 1),
        # so W[a, b] = sum_c W_parent[a, c] L_j[c, b] over c < 3, plus W_parent[a, 3] when b = 3.
        # One einsum over contiguous frames beats nine multiplies and six adds by about a third.
        np.einsum("acf,cbf->abf", out[:3, :3, p], rows[:, :, j], out=out[:3, :, j])
        out[:3, 3, j] += out[:3, 3, p]
    out[3, :3] = 0.0
    out[3, 3] = 1.0
    return out.transpose(3, 2, 0, 1)


_CHUNK = 8192  # joints composed together: a chunk's gathered rows stay in cache, and memory small


def _by_levels(out: np.ndarray, rows: np.ndarray, levels: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """`world_transforms` of a wide tree, depth by depth: `out` (4, 4, J, F) holds the root, `rows`
    (3, 4, J, F) the local rows, both contiguous. Each depth goes in chunks of joints: the parents'
    and the joints' own rows are gathered, multiplied with joints and frames as one long axis, and
    put back. Fancy indexing of a whole depth at once and an einsum whose innermost axis was a few
    frames long took 0.2 s for 200,000 joints."""
    frames = out.shape[3]
    top = out[:3]  # contiguous, so `take` reads it in place (it copies a non-contiguous input whole)
    for kids_all, parents_all in levels:
        for first in range(0, len(kids_all), _CHUNK):
            kids = kids_all[first:first + _CHUNK]
            count = len(kids)
            n = count * frames
            parent = np.take(top, parents_all[first:first + _CHUNK], axis=2)
            step = np.einsum("acn,cbn->abn", parent[:, :3].reshape(3, 3, n),
                             np.take(rows, kids, axis=2).reshape(3, 4, n))
            step[:, 3] += parent[:, 3].reshape(3, n)
            top[:, :, kids] = step.reshape(3, 4, count, frames)
    out[3, :3] = 0.0
    out[3, 3] = 1.0
    return out


def _levels(parents: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The joints below the root grouped by depth, each group with its parents, in depth order.
    A figure of thousands of segments on few levels then costs a few array operations, not one
    per joint (100,000 segments on the root took 1 s one by one)."""
    count = len(parents)
    below = parents[1:]
    if ((below < 0) | (below >= np.arange(1, count))).any():
        return None  # not parent-first: compose one by one
    # Depths by pointer jumping: each pass adds the depth of the ancestor a joint points at and
    # then points at that ancestor's ancestor, so a chain of n joints takes log2(n) passes.
    up = parents.copy()
    up[0] = 0
    depth = np.ones(count, dtype=np.int64)
    depth[0] = 0
    while (up != 0).any():
        depth += depth[up]
        up = up[up]
    depths = depth[1:]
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
