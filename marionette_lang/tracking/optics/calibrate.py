"""Calibration from a fixed grid of known lights, after the thesis's chapter 4: the host corrects each
camera's non-linearity through a lookup table that the grid initialises, then triangulates.

Per camera: a direct linear transform (DLT) gives the 3x4 projection from the lights' known
positions and their spots; an RQ split turns it into focal length, principal point, rotation and
position; a least-squares refinement then fits those together with the lens non-linearity, which
the DLT cannot see. The fitted non-linearity is tabulated over the whole sensor as a correction
lookup table, applied to every later spot by bilinear interpolation: the hardware-era method,
cheap per sample, and exact to a few hundredths of a sensor unit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import rq
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from marionette_lang.tracking.optics.camera import SENSOR_MAX, Camera, Lut, Rig, as_mat3, as_vec3

MIN_LIGHTS = 12  # the DLT needs 6 non-coplanar lights; twice that leaves the refinement some redundancy
LUT_NODES = 65  # 64-unit cells: bilinear error well under the 12-bit step for lenses of this kind


class CalibrationError(ValueError):
    """Grid observations a camera cannot be calibrated from; the message names the camera."""


@dataclass(frozen=True)
class CameraReport:
    """How well one camera was recovered. Sensor units throughout; `rms` is over u and v pooled, so it
    compares directly with the sensor's noise per axis (the RMS distance is sqrt(2) times it)."""

    name: str
    lights: int  # grid lights this camera saw
    rms: float  # reprojection RMS after refinement
    max_error: float  # largest reprojection distance, to spot a bad light
    dlt_rms: float  # reprojection RMS of the DLT alone: what modelling the non-linearity bought
    lut_error: float  # largest gap between the lookup table and the exact correction


@dataclass(frozen=True)
class CalibrationReport:
    cameras: tuple[CameraReport, ...]

    def text(self) -> str:
        """The table `marionette calibrate` prints."""
        rows = ["camera      lights     rms     max  dlt rms  lut err"]
        rows += [f"{c.name:<10} {c.lights:>7} {c.rms:>7.3f} {c.max_error:>7.3f} {c.dlt_rms:>8.2f} {c.lut_error:>8.4f}"
                 for c in self.cameras]
        return "\n".join(rows) + "\n(sensor units: rms over u and v, max as a distance)"


def grid_lights(depths: Sequence[float] = (-1.0, -0.5, 0.0, 0.5, 1.0), spacing: float = 0.2,
                half_width: float = 1.8, heights: tuple[float, float] = (0.0, 2.4),
                offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Known light positions (N, 3): a board of lights facing +X (towards the default rig) at each
    depth along X, `spacing` apart across Y and Z. `offset` shifts the lattice within the board,
    so a second grid of lights that calibration never saw can check it."""
    ys = np.arange(-half_width, half_width + 1e-9, spacing) + offset[0]
    zs = np.arange(heights[0], heights[1] + 1e-9, spacing) + offset[1]
    x, y, z = np.meshgrid(np.asarray(depths, dtype=np.float64), ys, zs, indexing="ij")
    return np.stack([x, y, z], -1).reshape(-1, 3)


def calibrate(grid_points: np.ndarray, observations: Sequence[np.ndarray] | np.ndarray,
              names: Sequence[str] | None = None, nodes: int = LUT_NODES) -> tuple[Rig, CalibrationReport]:
    """Calibrate every camera from the grid. `grid_points` (N, 3) metres; `observations` per camera
    (N, 2) sensor units, NaN where a light was unseen, or (F, N, 2) for a static grid sampled over
    F frames, averaged here. Returns the calibrated rig (with lookup tables) and the report."""
    points = np.asarray(grid_points, dtype=np.float64)
    views = [np.asarray(o, dtype=np.float64) for o in observations]
    names = list(names) if names is not None else [f"cam{i}" for i in range(len(views))]
    if points.ndim != 2 or points.shape[1] != 3 or len(names) != len(views) or not views:
        raise CalibrationError("calibration needs grid points (N, 3) and a named (N, 2) view per camera")
    cameras, luts, reports = [], [], []
    for name, uv in zip(names, views, strict=True):
        uv = _average(uv, len(points), name)
        seen = np.isfinite(uv).all(-1) & np.isfinite(points).all(-1)
        camera, report = calibrate_camera(name, points[seen], uv[seen])
        lut = build_lut(camera, nodes)
        cameras.append(camera)
        luts.append(lut)
        reports.append(replace(report, lut_error=lut_error(camera, lut)))
    rig = Rig(tuple(cameras), tuple(luts), tuple(r.rms for r in reports))
    return rig, CalibrationReport(tuple(reports))


def calibrate_camera(name: str, points: np.ndarray, uv: np.ndarray) -> tuple[Camera, CameraReport]:
    """One camera from lights it saw: DLT, RQ decomposition, then non-linear refinement."""
    if len(points) < MIN_LIGHTS:
        raise CalibrationError(f"camera {name}: saw {len(points)} grid lights, needs at least {MIN_LIGHTS}")
    spread = np.linalg.svd(points - points.mean(0), compute_uv=False)
    if spread[2] < 1e-3 * spread[0]:
        raise CalibrationError(f"camera {name}: the lights it saw lie in one plane; set the grid at two or more depths")
    projection = dlt(points, uv)
    start = decompose(name, projection)
    dlt_rms = _rms(start.project(points, visible_only=False) - uv)
    x0 = np.concatenate([[start.focal, *start.principal], Rotation.from_matrix(start.R).as_rotvec(),
                         start.position, np.zeros(4)])
    fit = least_squares(lambda p: (_camera(name, p).project(points, visible_only=False) - uv).ravel(),
                        x0, method="lm", x_scale="jac")
    camera = _camera(name, fit.x)
    error = camera.project(points, visible_only=False) - uv
    report = CameraReport(name, len(points), _rms(error), float(np.sqrt((error**2).sum(-1)).max()), dlt_rms, 0.0)
    return camera, report


def dlt(points: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """The 3x4 projection that best maps `points` (N, 3) to `uv` (N, 2) linearly, with both sides
    normalised first (Hartley) so the SVD's least-squares sense is balanced across coordinates."""
    t3, t2 = _normaliser(points), _normaliser(uv)
    x = np.hstack([points, np.ones((len(points), 1))]) @ t3.T
    y = np.hstack([uv, np.ones((len(uv), 1))]) @ t2.T
    zero = np.zeros_like(x)
    rows = np.concatenate([np.hstack([x, zero, -y[:, :1] * x]), np.hstack([zero, x, -y[:, 1:2] * x])])
    p = np.linalg.svd(rows, full_matrices=False)[2][-1].reshape(3, 4)
    return np.linalg.inv(t2) @ p @ t3


def decompose(name: str, projection: np.ndarray) -> Camera:
    """Split P = K [R | -R C] by RQ; signs are fixed so focal lengths are positive and R is proper.
    The model has one focal length (square sensor units), so the two DLT focal lengths are averaged."""
    p = projection if np.linalg.det(projection[:, :3]) > 0 else -projection
    k, r = rq(p[:, :3])
    signs = np.diag(np.sign(np.diag(k)))
    k, r = k @ signs, signs @ r
    k = k / k[2, 2]
    centre = -np.linalg.solve(p[:, :3], p[:, 3])
    return Camera(name, float((k[0, 0] + k[1, 1]) / 2), (float(k[0, 2]), float(k[1, 2])), as_mat3(r), as_vec3(centre))


def build_lut(camera: Camera, nodes: int = LUT_NODES) -> Lut:
    """Tabulate the camera's correction at `nodes` x `nodes` points over the sensor (rounded to 1e-4
    sensor units, far below the noise, so rig.json stays readable)."""
    u, v = np.meshgrid(np.linspace(0.0, SENSOR_MAX, nodes), np.linspace(0.0, SENSOR_MAX, nodes))
    node = np.stack([u, v], -1)
    shift = camera.undistort(node) - node
    return Lut(np.round(shift[..., 0], 4), np.round(shift[..., 1], 4))


def correct(lut: Lut, uv: np.ndarray) -> np.ndarray:
    """Observed spots (..., 2) to pinhole sensor units by bilinear lookup; NaN stays NaN."""
    uv = np.asarray(uv, dtype=np.float64)
    t = uv / lut.step
    finite = np.isfinite(t).all(-1)
    t = np.where(finite[..., None], t, 0.0)
    cell = np.clip(np.floor(t).astype(np.intp), 0, lut.nodes - 2)
    w = t - cell
    wu, wv = w[..., :1], w[..., 1:]
    table = lut.table  # (nodes * nodes, 2), made once: stacking it per call moved 67 KB a camera a frame
    k = cell[..., 1] * lut.nodes + cell[..., 0]
    top = table[k] * (1 - wu) + table[k + 1] * wu
    k += lut.nodes
    bottom = table[k] * (1 - wu) + table[k + 1] * wu
    out = uv + top * (1 - wv) + bottom * wv
    out[~finite] = np.nan
    return out


def lut_error(camera: Camera, lut: Lut) -> float:
    """The table's worst error against the exact correction, at the cell centres where bilinear
    interpolation is furthest from its nodes."""
    mid = (np.arange(lut.nodes - 1) + 0.5) * lut.step
    u, v = np.meshgrid(mid, mid)
    spots = np.stack([u, v], -1)
    return float(np.sqrt(((correct(lut, spots) - camera.undistort(spots)) ** 2).sum(-1)).max())


def _camera(name: str, p: np.ndarray) -> Camera:
    """The camera a refinement parameter vector stands for: focal, principal point, rotation vector,
    position, distortion."""
    k1, k2, p1, p2 = (float(x) for x in p[9:13])
    return Camera(name, float(p[0]), (float(p[1]), float(p[2])), as_mat3(Rotation.from_rotvec(p[3:6]).as_matrix()),
                  as_vec3(p[6:9]), (k1, k2, p1, p2))


def _average(uv: np.ndarray, lights: int, name: str) -> np.ndarray:
    """A static grid seen over several frames: the mean of each light's spots (the noise averages down)."""
    if uv.ndim == 3:
        seen = np.isfinite(uv).all(-1, keepdims=True)
        count = seen.sum(0)
        with np.errstate(invalid="ignore"):
            uv = np.where(seen, uv, 0.0).sum(0) / count
    if uv.shape != (lights, 2):
        raise CalibrationError(f"camera {name}: observations must be ({lights}, 2) or (frames, {lights}, 2)")
    return uv


def _normaliser(x: np.ndarray) -> np.ndarray:
    centre = x.mean(0)
    scale = np.sqrt(x.shape[1]) / np.sqrt(((x - centre) ** 2).sum(-1)).mean()
    t = np.diag([scale] * x.shape[1] + [1.0])
    t[:-1, -1] = -scale * centre
    return t


def _rms(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(error**2)))
