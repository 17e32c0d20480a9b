"""Rigid skinning: points fixed in a segment's frame follow that segment's transform.

This is UsdSkel's linear blend skinning with one joint and weight 1 per point, written out:
each segment's `Cloud` and `Sticks` prim is moved by its joint's transform (usd.geometry),
so the runtime and every consumer that evaluates transforms pose the same points.
"""

from __future__ import annotations

import numpy as np


def runs(owner: np.ndarray) -> list[tuple[int, int, int]]:
    """(start, stop, owner) of each run of equal values in `owner` (points grouped by joint)."""
    if len(owner) == 0:
        return []
    cuts = np.flatnonzero(np.diff(owner)) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [len(owner)]])
    return [(int(a), int(b), int(owner[a])) for a, b in zip(starts, stops, strict=True)]


def _rigid(transforms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J, 3, 3) each joint's rotation transposed (it acts on row vectors) and (J, 3) its
    translation, both contiguous: the small matrix products below run about twice as fast
    on contiguous operands as on views into the (J, 4, 4) stack (bench row 3b)."""
    rotations = np.ascontiguousarray(np.swapaxes(transforms[:, :3, :3], -1, -2))
    return rotations, np.ascontiguousarray(transforms[:, :3, 3])


def pose_points(local: np.ndarray, owner: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """(N, 3) points in their owners' frames and (J, 4, 4) transforms of one frame -> (N, 3).

    Points should be grouped by owner (as the cloud sampler emits them): one matrix
    product per run, written in place, keeps this at numpy speed without gathering a
    matrix per point.
    """
    out = np.empty_like(local)
    rotations, translations = _rigid(transforms)
    for start, stop, j in runs(owner):
        run = out[start:stop]
        np.matmul(local[start:stop], rotations[j], out=run)
        run += translations[j]
    return out


def pose_vectors(local: np.ndarray, owner: np.ndarray, transforms: np.ndarray) -> np.ndarray:
    """Like `pose_points` for directions (normals): rotation only."""
    out = np.empty_like(local)
    rotations, _ = _rigid(transforms)
    for start, stop, j in runs(owner):
        np.matmul(local[start:stop], rotations[j], out=out[start:stop])
    return out
