"""Triangulation: each LED's position from its corrected spots in two or more cameras.

Every spot defines a ray from its camera's lens centre. The first estimate is the point nearest all
rays in the least-squares sense (the midpoint of the two rays for a pair, in closed form). That
weighs a millimetre off a far camera's ray like one off a near camera's, though the near camera
measured it better, so one Gauss-Newton step on the reprojection error then moves the point to
where the spots themselves disagree least. All of it is 3x3 algebra batched over frames x LEDs,
so a long take and a live frame run the same code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.tracking.optics.calibrate import correct
from marionette_lang.tracking.optics.camera import Rig

CHUNK = 1 << 14  # LED samples per batch: amortises numpy's overhead and keeps the temporaries in cache
MIN_SINE = 1e-4  # rays meeting at a smaller angle (radians) give no depth; the system's det is its sine squared


@dataclass(frozen=True, eq=False)
class Triangulation:
    """`points` (..., 3) metres, NaN where fewer than two cameras saw the LED or the rays do not meet in
    front of the cameras; `residual` (...) reprojection RMS over u and v of the cameras used, sensor
    units, for outlier checks; `views` (...) how many cameras saw the LED."""

    points: np.ndarray
    residual: np.ndarray
    views: np.ndarray


def reconstruct(rig: Rig, spots: np.ndarray, *, axis: int = 0, refine: bool = True) -> Triangulation:
    """Observed spots (sensor units, cameras along `axis`: 1 for the protocol's (F, C, N, 2) layout)
    straight from the cameras: lookup-table correction, then triangulation."""
    if len(rig.luts) != len(rig.cameras):
        raise ValueError("the rig has no lookup tables: calibrate it first (`marionette calibrate`)")
    spots = np.moveaxis(np.asarray(spots, dtype=np.float64), axis, 0)
    if spots.shape[0] != len(rig.cameras):
        raise ValueError(f"spots hold {spots.shape[0]} cameras along axis {axis}, the rig has {len(rig.cameras)}")
    return triangulate(rig, np.stack([correct(lut, s) for lut, s in zip(rig.luts, spots, strict=True)]), refine=refine)


def triangulate(rig: Rig, uv: np.ndarray, *, axis: int = 0, refine: bool = True) -> Triangulation:
    """Corrected (pinhole) sensor units, cameras along `axis` (C, ..., 2 by default), NaN where a
    camera saw nothing, to 3D points over the remaining axes."""
    uv = np.moveaxis(np.asarray(uv, dtype=np.float64), axis, 0)
    if uv.ndim < 2 or uv.shape[0] != len(rig.cameras) or uv.shape[-1] != 2:
        raise ValueError(f"spots must be ({len(rig.cameras)} cameras, ..., 2), not {uv.shape}")
    shape = uv.shape[1:-1]
    flat = uv.reshape(len(rig.cameras), -1, 2)
    total = flat.shape[1]
    points, residual, views = np.empty((total, 3)), np.empty(total), np.empty(total, dtype=np.int8)
    model = _Model(rig)
    for start in range(0, total, CHUNK):
        part = slice(start, start + CHUNK)
        points[part], residual[part], views[part] = model.solve(flat[:, part], refine)
    return Triangulation(points.reshape(*shape, 3), residual.reshape(shape), views.reshape(shape))


class _Model:
    """The rig's cameras as arrays, taken once per call. The loops below run over cameras (two or a
    few), each step vectorised over every LED sample of a batch."""

    def __init__(self, rig: Rig) -> None:
        self.cameras = [(c.R, np.array(c.position), c.focal, np.array(c.principal)) for c in rig.cameras]

    def solve(self, uv: np.ndarray, refine: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        seen = np.isfinite(uv).all(-1)  # (C, M)
        obs = np.where(seen[..., None], uv, 0.0)
        views = seen.sum(0)
        # Nearest point to all rays: the sum over cameras of (I - d d^T)(X - C) is zero.
        a = [np.zeros(len(views)) for _ in _PAIRS]
        b = np.zeros((len(views), 3))
        for (rot, centre, focal, principal), w, spots in zip(self.cameras, seen, obs, strict=True):
            xy = (spots - principal) / focal  # normalised pinhole coordinates; the ray is R^T (x, y, 1)
            d = xy[:, :1] * rot[0] + xy[:, 1:] * rot[1] + rot[2]
            d *= (w / np.sqrt((d * d).sum(-1)))[:, None]  # unit rays, zero where the camera saw nothing
            for k, (i, j) in enumerate(_PAIRS):
                a[k] += (w if i == j else 0.0) - d[:, i] * d[:, j]
            b += w[:, None] * centre - d * (d @ centre)[:, None]
        x, det = _solve_symmetric(a, b)
        ok = (views >= 2) & (det > MIN_SINE**2)
        x = np.where(ok[:, None], x, 0.0)
        if refine:
            x = x + self._step(x, obs, seen)
        squares = np.zeros(len(views))
        for camera, w, spots in zip(self.cameras, seen, obs, strict=True):
            r, _, _, depth = self._reproject(camera, x, spots, w)
            squares += (r * r).sum(-1)
            ok &= (depth > 0) | ~w
        with np.errstate(invalid="ignore", divide="ignore"):
            residual = np.sqrt(squares / (2 * views))
        x[~ok] = np.nan
        residual[~ok] = np.nan
        return x, residual, views

    @staticmethod
    def _reproject(camera: tuple[np.ndarray, np.ndarray, float, np.ndarray], x: np.ndarray, spots: np.ndarray,
                   w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One camera's residuals (M, 2) against `x` (M, 3), zero where unseen, with the ratios x/z,
        y/z and 1/z behind them and the point's depth in that camera."""
        rot, centre, focal, principal = camera
        cam = (x - centre) @ rot.T
        depth = cam[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(w, 1.0 / depth, 0.0)
        ratio = cam[:, :2] * inv[:, None]
        return (spots - focal * ratio - principal) * w[:, None], ratio, inv, depth

    def _step(self, x: np.ndarray, obs: np.ndarray, seen: np.ndarray) -> np.ndarray:
        """One Gauss-Newton step on the reprojection error: solve J^T J step = J^T r."""
        h = [np.zeros(len(x)) for _ in _PAIRS]
        g = np.zeros_like(x)
        for camera, w, spots in zip(self.cameras, seen, obs, strict=True):
            r, ratio, inv, _ = self._reproject(camera, x, spots, w)
            rot, scale = camera[0], (camera[2] * inv)[:, None]
            ju = scale * (rot[0] - ratio[:, :1] * rot[2])  # du/dX = f / z (R row 0 - x/z R row 2)
            jv = scale * (rot[1] - ratio[:, 1:] * rot[2])
            for k, (i, j) in enumerate(_PAIRS):
                h[k] += ju[:, i] * ju[:, j] + jv[:, i] * jv[:, j]
            g += ju * r[:, :1] + jv * r[:, 1:]
        return _solve_symmetric(h, g)[0]


_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _solve_symmetric(a: list[np.ndarray], b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched symmetric 3x3 solve by cofactors (entries in `_PAIRS` order), several times faster than
    a LAPACK call per matrix; singular systems give a zero step and det 0 for the caller to reject."""
    a00, a01, a02, a11, a12, a22 = a
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(det != 0, 1.0 / det, 0.0)
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    x = np.stack([c00 * b0 + c01 * b1 + c02 * b2, c01 * b0 + c11 * b1 + c12 * b2, c02 * b0 + c12 * b1 + c22 * b2], -1)
    return x * scale[:, None], det
