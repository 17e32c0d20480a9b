"""Curves through a script's keys (issue 4): eases, splines in time, slerp, and joint limits.

Every function takes arrays of script times and is vectorised over them; key values are
(K, ...) arrays, so one call serves every angle of every segment, or the root translation.
The compiler checks limits on exactly the frames the runtime samples, with `hold_limits`,
and the runtime applies the same function: a no-op for a program that compiled without
`--clamp`, and the clamped values USD must hold for one that compiled with it.
"""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import EASES, Body
from marionette_lang.runtime.rotations import continuous, euler_quaternions, matrix_euler

LIMIT_TOLERANCE = 1e-9  # radians: as the compiler's check of key poses
LOCK_ZERO = 1e-12  # a locked axis this close to 0 counts as 0
TURN = 2.0 * np.pi
SLERP_GRID = 32  # steps per interval of the path that slerped angles are made continuous along


def ease_codes(eases: tuple[str, ...], count: int) -> np.ndarray | None:
    """(count,) indices into EASES, or None when every interval is linear."""
    if not any(e != "linear" for e in eases):
        return None
    return np.array([EASES.index(e) for e in eases] + [0] * (count - len(eases)), dtype=np.int64)


def ease(codes: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Eased fractions of their intervals. in, out and in_out are the cubic Hermite warps of
    [0, 1] whose end slopes are (0, 1), (1, 0) and (0, 0): monotonic, and at a slope of 1 they
    meet the linear speed. hold stays at 0 until the interval ends."""
    u2, u3 = u * u, u * u * u
    return np.select([codes == 1, codes == 2, codes == 3, codes == 4],
                     [2.0 * u2 - u3, u + u2 - u3, 3.0 * u2 - 2.0 * u3, np.where(u >= 1.0, 1.0, 0.0)], u)


def warp(times: np.ndarray, codes: np.ndarray | None, t: np.ndarray) -> np.ndarray:
    """Times `t` held within the keys' and, with eases, warped inside each interval, so that a
    curve evaluated at the result still passes through its keys."""
    t = np.clip(t, times[0], times[-1])
    if codes is None or len(times) < 2:
        return t
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = times[i + 1] - times[i]
    return times[i] + ease(codes[i], (t - times[i]) / span) * span


def _column(a: np.ndarray, ndim: int) -> np.ndarray:
    return a.reshape(a.shape + (1,) * (ndim - 1))


def spline(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Catmull-Rom through the keys with tangents (p[i+1] - p[i-1]) / (t[i+1] - t[i-1]) in time
    (one-sided at the ends): C1 in time, whatever the spacing of the keys."""
    if len(times) < 2:
        return np.broadcast_to(values[0], t.shape + values.shape[1:]).copy()
    slopes = np.empty_like(values)
    slopes[1:-1] = (values[2:] - values[:-2]) / _column(times[2:] - times[:-2], values.ndim)
    slopes[0] = (values[1] - values[0]) / (times[1] - times[0])
    slopes[-1] = (values[-1] - values[-2]) / (times[-1] - times[-2])
    from scipy.interpolate import CubicHermiteSpline  # here, not at the top: half a second of start-up

    return CubicHermiteSpline(times, values, slopes, axis=0)(np.clip(t, times[0], times[-1]))


def bspline(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The clamped cubic B-spline whose knots are the key times and whose control points are the
    key values, the first and last doubled (K + 2 points for K + 6 knots): C2, through the first and
    last key with zero speed, and inside the keys' convex hull, so it only approximates inner keys."""
    if len(times) < 2:
        return np.broadcast_to(values[0], t.shape + values.shape[1:]).copy()
    knots = np.concatenate([np.repeat(times[:1], 3), times, np.repeat(times[-1:], 3)])
    controls = np.concatenate([values[:1], values, values[-1:]])
    from scipy.interpolate import BSpline

    return BSpline(knots, controls, 3, axis=0)(np.clip(t, times[0], times[-1]))


# -- slerp ------------------------------------------------------------------------------------

def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (x, y, z, w) -> (..., 3, 3), the inverse of `euler_quaternions`'s map."""
    x, y, z, w = (q[..., i] for i in range(4))
    out = np.empty((*q.shape[:-1], 3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - z * w)
    out[..., 0, 2] = 2 * (x * z + y * w)
    out[..., 1, 0] = 2 * (x * y + z * w)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - x * w)
    out[..., 2, 0] = 2 * (x * z - y * w)
    out[..., 2, 1] = 2 * (y * z + x * w)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (..., 4) by fractions u (..., 1)."""
    dot = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    small = theta < 1e-9
    sin = np.where(small, 1.0, np.sin(theta))
    a = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / sin)
    b = np.where(small, u, np.sin(u * theta) / sin)
    q = a * q0 + b * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def nearest(angles: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The angles equal as a rotation to `angles` that lie nearest `ref`: of matrix_euler's two
    solutions (x, y, z) and (x + pi, pi - y, z + pi), each moved by whole turns toward `ref`."""
    other = angles + np.array([np.pi, 0.0, np.pi])
    other[..., 1] = np.pi - angles[..., 1]
    best = None
    for cand in (angles, other):
        cand = cand + TURN * np.round((ref - cand) / TURN)
        if best is None:
            best = cand
        else:
            closer = np.sum((cand - ref) ** 2, axis=-1, keepdims=True) < np.sum((best - ref) ** 2, axis=-1,
                                                                                   keepdims=True)
            best = np.where(closer, cand, best)
    assert best is not None
    return best


def slerp_angles(times: np.ndarray, angles: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(K, S, 3) key angles slerped along the shorter arc at (warped) times t -> (F, S, 3).

    The angles pass through each key as written at its frame and are continuous between keys:
    each frame takes the solution nearest a path continued from the key before over a fixed grid,
    so a frame's value depends on its time only, not on which other frames are sampled.
    """
    if len(times) < 2:
        return np.broadcast_to(angles[0], t.shape + angles.shape[1:]).copy()
    quats = continuous(euler_quaternions(angles))  # consecutive keys in one hemisphere: short arcs
    grid = np.linspace(0.0, 1.0, SLERP_GRID + 1)[None, :, None, None]
    path = matrix_euler(quaternion_matrices(slerp(quats[:-1, None], quats[1:, None], grid)))
    refs = [angles[:-1]]
    for j in range(1, SLERP_GRID + 1):  # over grid steps, each vectorised over keys and segments
        refs.append(nearest(path[:, j], refs[-1]))
    ref_path = np.stack(refs, axis=1)  # (K - 1, G + 1, S, 3)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    u = np.clip((t - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)
    g = u * SLERP_GRID
    j = np.minimum(g.astype(np.int64), SLERP_GRID - 1)
    w = _column(g - j, 3)
    ref = ref_path[i, j] * (1.0 - w) + ref_path[i, j + 1] * w
    out = nearest(matrix_euler(quaternion_matrices(slerp(quats[i], quats[i + 1], _column(u, 3)))), ref)
    out[u <= 0.0] = angles[i[u <= 0.0]]
    out[u >= 1.0] = angles[i[u >= 1.0] + 1]
    return out


# -- limits -----------------------------------------------------------------------------------

def fixed_axes(body: Body) -> np.ndarray:
    """(S,) whether a segment has an axis its limits fix (lo == hi): such a joint cannot turn about
    every axis, so slerp's shortest arc would leave its range; it is interpolated (and layered) per angle."""
    return np.array([any(r is not None and r[0] == r[1] for r in s.limits) for s in body.segments], dtype=bool)


def hold_limits(angles: np.ndarray, body: Body) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(F, S, 3) angles held to the body's limits and locks, as the compiler does for key poses.

    Returns the held angles, the (F, S, 3) mask of values clamped into a limit and the (F, S)
    mask of frames whose lock was broken (locked axis set to 0). Values within the tolerance are
    left exactly as they are. (A limit of a whole turn or more is no limit: compiler.bodies has
    made it None.)
    """
    segs = body.segments
    lo = np.array([[-np.inf if lim is None else lim[0] for lim in s.limits] for s in segs]).reshape(-1, 3)
    hi = np.array([[np.inf if lim is None else lim[1] for lim in s.limits] for s in segs]).reshape(-1, 3)
    out = angles.copy()
    outside = (out < lo - LIMIT_TOLERANCE) | (out > hi + LIMIT_TOLERANCE)
    if outside.any():
        out = np.where(outside, np.clip(out, lo, hi), out)
    broken = np.zeros(out.shape[:2], dtype=bool)
    for n, seg in enumerate(segs):
        lock = seg.lock
        if lock is None:
            continue
        hit = (np.abs(out[:, n, lock.axis]) > LOCK_ZERO) & ~(out[:, n, lock.cond_axis] > lock.threshold)
        if hit.any():
            out[hit, n, lock.axis] = 0.0
            broken[:, n] = hit
    return out, outside, broken
