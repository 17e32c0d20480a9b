"""Rotations in the thesis's convention (SPEC section 5).

`Rx(a)` turns clockwise looking from +x toward the origin, which is the standard
right-handed rotation by -a; likewise `Ry`, `Rz`. A segment's rotation is
`Rz(z) @ Ry(y) @ Rx(x)` with column vectors.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np


def euler_matrices(angles: np.ndarray) -> np.ndarray:
    """(..., 3) angles (x, y, z) in radians -> (..., 3, 3) matrices Rz(z) Ry(y) Rx(x)."""
    out = np.empty((*angles.shape[:-1], 3, 3))
    for k, entry in enumerate(euler_entries(angles[..., 0], angles[..., 1], angles[..., 2])):
        out[..., k // 3, k % 3] = entry
    return out


def euler_entries(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> Iterator[np.ndarray]:
    """The nine entries of Rz(z) Ry(y) Rx(x), row by row, each shaped as the angles: what
    `euler_matrices` stacks, and what a caller with another layout (runtime.fk) stores itself.
    One at a time, so a caller that stores each holds one entry's memory, not nine."""
    # Clockwise angles: substitute -a into the standard right-handed formulas.
    cx, cy, cz = np.cos(x), np.cos(y), np.cos(z)
    sx, sy, sz = -np.sin(x), -np.sin(y), -np.sin(z)
    yield cz * cy
    yield cz * sy * sx - sz * cx
    yield cz * sy * cx + sz * sx
    yield sz * cy
    yield sz * sy * sx + cz * cx
    yield sz * sy * cx - cz * sx
    yield -sy
    yield cy * sx
    yield cy * cx


def euler_quaternions(angles: np.ndarray) -> np.ndarray:
    """(..., 3) angles -> (..., 4) unit quaternions (x, y, z, w) equal to `euler_matrices`."""
    hx, hy, hz = (-0.5 * angles[..., i] for i in range(3))
    cx, cy, cz = np.cos(hx), np.cos(hy), np.cos(hz)
    sx, sy, sz = np.sin(hx), np.sin(hy), np.sin(hz)
    # qz * qy * qx, each a rotation about its axis by the negated angle.
    w = cz * cy * cx + sz * sy * sx
    x = cz * cy * sx - sz * sy * cx
    y = cz * sy * cx + sz * cy * sx
    z = sz * cy * cx - cz * sy * sx
    return np.stack([x, y, z, w], axis=-1)


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 4) x (..., 4) -> (..., 4): the Hamilton product a b of quaternions (x, y, z, w), the
    rotation that turns by b, then by a (with column vectors, its matrix is M(a) M(b))."""
    ax, ay, az, aw = (a[..., i] for i in range(4))
    bx, by, bz, bw = (b[..., i] for i in range(4))
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def continuous(quats: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 (frames) so consecutive quaternions lie in one hemisphere.

    q and -q are the same rotation, but tools that interpolate between time samples
    would take the long way round across a sign flip; the first frame has w >= 0.
    """
    q = quats.copy()
    first = np.where(q[:1, ..., 3:4] < 0, -1.0, 1.0)
    q[:1] *= first
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1, keepdims=True)
        flips = np.where(dots < 0, -1.0, 1.0)
        q[1:] *= np.cumprod(flips, axis=0)
    return q


def matrix_quaternions(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices (column vectors) -> (..., 4) unit quaternions (x, y, z, w).

    Shepperd's method: each quaternion is built from its largest component, so no division
    comes near zero."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    squares = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22], -1)
    big = np.argmax(squares, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(squares, big[..., None], -1)[..., 0], 1e-300))
    zx, xz = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0]
    yx, xy = m[..., 1, 0] - m[..., 0, 1], m[..., 0, 1] + m[..., 1, 0]
    ab, bc = m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    q = np.empty((*m.shape[:-2], 4))
    cases = [(zx, xy, ab, 0), (xz, xy, bc, 1), (yx, ab, bc, 2)]  # (w's part, the other two) when x, y or z is largest
    for w_part, p1, p2, k in cases:
        sel = big == k
        others = [i for i in range(3) if i != k]
        q[sel, k] = 0.25 * s[sel]
        q[sel, others[0]] = p1[sel] / s[sel]
        q[sel, others[1]] = p2[sel] / s[sel]
        q[sel, 3] = w_part[sel] / s[sel]
    sel = big == 3
    q[sel, 3] = 0.25 * s[sel]
    q[sel, 0], q[sel, 1], q[sel, 2] = zx[sel] / s[sel], xz[sel] / s[sel], yx[sel] / s[sel]
    return q


def rz(angle: float) -> np.ndarray:
    """A 4x4 rotation about z by `angle` in the thesis's convention (the figure's facing)."""
    out = np.eye(4)
    out[:3, :3] = euler_matrices(np.array([0.0, 0.0, angle]))
    return out


def matrix_euler(matrices: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) angles (x, y, z) with `euler_matrices(a) == m`.

    The inverse of `euler_matrices`: y lies in [-pi/2, pi/2]. At gimbal lock (|y| = pi/2)
    x and z turn about the same axis, so x takes the whole turn and z is 0.
    """
    m = np.asarray(matrices, dtype=np.float64)
    # Standard Z-Y-X angles (a, b, c) of m = Rz(a) Ry(b) Rx(c); the thesis's angles are their negatives.
    sb = np.clip(-m[..., 2, 0], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.hypot(m[..., 0, 0], m[..., 1, 0])
    locked = cb < 1e-9
    a = np.where(locked, 0.0, np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    c = np.where(locked, np.arctan2(-m[..., 1, 2], m[..., 1, 1]), np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    return -np.stack([c, b, a], axis=-1)
