"""The thesis's "cloud person": random points inside an ellipsoid around each segment.

Each point's position along the segment axis, angle about it and distance from it are
all randomised (thesis chapter 3, the figure-14 method), so no slices show. Radii are
drawn uniform in distance rather than in area, which packs points toward the axis;
a `bones` share of the points is drawn much closer still, so light "bones" show through
darker flesh. Colour grades from bone to flesh with distance from the axis. Normals
are the ellipsoid's surface normal direction at each point, so the cloud can be lit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BONE_RADIUS = 0.18  # bone points lie within this share of the local radius
REACH = 0.5  # the ellipsoid reaches past each segment end by this share of its radius


@dataclass(frozen=True)
class Cloud:
    """Points in their segments' local frames, with the segment each belongs to."""

    local: np.ndarray  # (N, 3) in the segment frame
    segment: np.ndarray  # (N,) segment index
    colors: np.ndarray  # (N, 3) linear RGB in 0..1
    normals: np.ndarray  # (N, 3) unit, segment frame


def ellipsoids(lengths: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre z, half-axis along z and volume of each segment's ellipsoid."""
    half = lengths / 2 + REACH * radii
    return lengths / 2, half, 4.0 / 3.0 * np.pi * half * radii * radii


def allocate(total: int, volumes: np.ndarray) -> np.ndarray:
    """Points per segment in proportion to volume, summing exactly to `total` (largest remainder)."""
    if total == 0 or volumes.sum() <= 0:
        return np.zeros(len(volumes), dtype=np.int64)
    share = volumes / volumes.sum() * total
    counts = np.floor(share).astype(np.int64)
    order = np.argsort(-(share - counts), kind="stable")
    counts[order[: total - counts.sum()]] += 1
    return counts


def sample(lengths: np.ndarray, radii: np.ndarray, total: int, seed: int, bones: float,
           bone_color: np.ndarray, flesh_color: np.ndarray, skip: np.ndarray | None = None) -> Cloud:
    """`total` points over the segments (those in `skip`, such as the root, get none)."""
    centre, half, volume = ellipsoids(lengths, radii)
    if skip is not None:
        volume = np.where(skip, 0.0, volume)
    counts = allocate(total, volume)
    seg = np.repeat(np.arange(len(lengths)), counts)
    rng = np.random.default_rng(seed)
    u, angle, v, is_bone = rng.random((4, len(seg)))  # `total`, or none when no segment has volume
    t = 2.0 * u - 1.0  # position along the axis, -1..1 of the half-axis
    r = radii[seg]
    reach = r * np.sqrt(1.0 - t * t)  # the ellipsoid's radius at that height
    frac = np.where(is_bone < bones, BONE_RADIUS * v, v)
    rho = reach * frac
    theta = 2.0 * np.pi * angle
    x, y = rho * np.cos(theta), rho * np.sin(theta)
    dz = half[seg] * t  # height above the ellipsoid's centre
    local = np.empty((len(seg), 3))
    local[:, 0], local[:, 1], local[:, 2] = x, y, centre[seg] + dz
    # Normals: the gradient (x / r^2, y / r^2, dz / h^2) of the ellipsoid's equation, normalised;
    # worked column by column, which is several times faster than on (N, 3) stacks.
    inv_r2 = 1.0 / (r * r)
    gx, gy, gz = x * inv_r2, y * inv_r2, dz / half[seg] ** 2
    norm = np.sqrt(gx * gx + gy * gy + gz * gz)
    flat = norm <= 1e-12  # the centre itself: any direction will do
    inv = 1.0 / np.where(flat, 1.0, norm)
    normals = np.empty_like(local)
    normals[:, 0], normals[:, 1], normals[:, 2] = gx * inv, gy * inv, gz * inv
    if flat.any():
        normals[flat] = (0.0, 0.0, 1.0)
    mix = frac[:, None]  # the share of the local radius: bone points light, the outer flesh dark
    colors = bone_color + mix * (flesh_color - bone_color)
    return Cloud(local, seg, colors, normals)
