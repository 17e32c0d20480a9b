"""Tracker cameras: a pinhole with lens non-linearity in front of a 12-bit lateral-effect photodiode.

The photodiode reports the centroid of one light spot as two 12-bit codes, so a camera here maps
world points to continuous sensor units (what the spot's centroid is) and `quantize` turns those
into the codes the hardware sends. A `Rig` is the cameras plus, once calibrated, each camera's
correction lookup table; it is stored as `rig.json` (docs/calibration.md).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from marionette_lang.core.inputs import InputError, read_bounded
from marionette_lang.core.outputs import write_text_atomic

SENSOR_MAX = 4095  # codes 0..4095 on u and v; continuous units run from -0.5 to 4095.5
CENTRE = SENSOR_MAX / 2
MISSING = -1  # the code of a spot the camera did not see
FORMAT = "marionette-rig"
VERSION = 1
MAX_LUT_NODES = 1025
MAX_RIG_BYTES = 1 << 28  # a rig of many cameras with full lookup tables is tens of MB; more is not a rig

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


class RigError(ValueError):
    """A rig that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class Camera:
    """One camera. `rotation` maps world to camera axes: its rows are the camera's right, down and
    viewing directions in world coordinates; `position` is the lens centre in world metres (+Z up).
    `focal` and `principal` are in sensor units; `distortion` is (k1, k2, p1, p2), Brown-Conrady
    on normalised coordinates, standing for the lens and the photodiode's own non-linearity."""

    name: str
    focal: float
    principal: tuple[float, float]
    rotation: Mat3
    position: Vec3
    distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        numbers = np.array([self.focal, *self.principal, *self.position, *self.distortion], dtype=np.float64)
        if not self.name or not np.isfinite(numbers).all() or self.focal <= 0:
            raise ValueError(f"camera {self.name!r}: needs a name, a positive focal length and finite values")
        r = self.R
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise ValueError(f"camera {self.name!r}: rotation is not a proper rotation matrix")

    @classmethod
    def looking_at(cls, name: str, position: Vec3, target: Vec3, focal: float,
                   principal: tuple[float, float] = (CENTRE, CENTRE),
                   distortion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> Camera:
        """A camera aimed at `target` with no roll: its sensor's v axis points down towards -Z."""
        forward = np.subtract(target, position, dtype=np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return cls(name, float(focal), principal, as_mat3((right, down, forward)), as_vec3(position), distortion)

    @property
    def R(self) -> np.ndarray:
        return np.array(self.rotation, dtype=np.float64)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.focal, 0.0, self.principal[0]], [0.0, self.focal, self.principal[1]], [0, 0, 1.0]])

    @property
    def P(self) -> np.ndarray:
        """The 3x4 pinhole projection: what lookup-table-corrected coordinates obey."""
        r = self.R
        return self.K @ np.hstack([r, -(r @ np.array(self.position))[:, None]])

    @property
    def radius_limit(self) -> float:
        """Normalised radius where the radial polynomial stops growing; beyond it the model would
        fold far-off points back onto the sensor, so they count as unseen."""
        k1, k2 = self.distortion[:2]
        roots = np.roots([5 * k2, 3 * k1, 1.0]) if k2 else np.array([-1 / (3 * k1)] if k1 else [])
        s = [x.real for x in np.atleast_1d(roots) if abs(x.imag) < 1e-12 and x.real > 0]
        return float(np.sqrt(min(s))) if s else float("inf")

    def project(self, points: np.ndarray, *, visible_only: bool = True) -> np.ndarray:
        """World points (..., 3) to sensor units (..., 2). With `visible_only`, points behind the lens,
        beyond `radius_limit` or off the sensor are NaN (the camera sees no spot)."""
        cam = (np.asarray(points, dtype=np.float64) - np.array(self.position)) @ self.R.T
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xy = cam[..., :2] / cam[..., 2:3]
            uv = self.focal * self._distort(xy) + np.array(self.principal)
        if visible_only:
            seen = (cam[..., 2] > 0) & ((xy**2).sum(-1) < self.radius_limit**2)
            seen &= ((uv >= -0.5) & (uv < SENSOR_MAX + 0.5)).all(-1)
            uv[~seen] = np.nan
        return uv

    def undistort(self, uv: np.ndarray, iterations: int = 12) -> np.ndarray:
        """Observed sensor units (..., 2) to ideal pinhole units, inverting the distortion by Newton's
        method; the analytic reference the lookup table is built from and checked against."""
        c = np.array(self.principal)
        target = (np.asarray(uv, dtype=np.float64) - c) / self.focal
        xy = target.copy()
        k1, k2, p1, p2 = self.distortion
        for _ in range(iterations):
            x, y = xy[..., 0], xy[..., 1]
            s = x * x + y * y
            g = 1 + k1 * s + k2 * s * s
            dg = 2 * (k1 + 2 * k2 * s)
            a = g + x * x * dg + 2 * p1 * y + 6 * p2 * x
            b = x * y * dg + 2 * p1 * x + 2 * p2 * y
            d = g + y * y * dg + 6 * p1 * y + 2 * p2 * x
            e = self._distort(xy) - target
            det = a * d - b * b
            xy = xy - np.stack([d * e[..., 0] - b * e[..., 1], a * e[..., 1] - b * e[..., 0]], -1) / det[..., None]
        return self.focal * xy + c

    def _distort(self, xy: np.ndarray) -> np.ndarray:
        k1, k2, p1, p2 = self.distortion
        x, y = xy[..., 0], xy[..., 1]
        s = x * x + y * y
        g = 1 + k1 * s + k2 * s * s
        xy_d = x * g + 2 * p1 * x * y + p2 * (s + 2 * x * x), y * g + p1 * (s + 2 * y * y) + 2 * p2 * x * y
        return np.stack(xy_d, -1)


def as_vec3(values: Iterable[float]) -> Vec3:
    """Three plain floats (never -0.0, which would print as such in rig.json)."""
    x, y, z = (float(v) + 0.0 for v in values)
    return (x, y, z)


def as_mat3(rows: Iterable[Iterable[float]]) -> Mat3:
    a, b, c = (as_vec3(row) for row in rows)
    return (a, b, c)


def quantize(uv: np.ndarray) -> np.ndarray:
    """Sensor units to the photodiode's 12-bit codes (int16); unseen or off-sensor spots are MISSING."""
    uv = np.asarray(uv, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        codes = np.floor(uv + 0.5)
        bad = ~((codes >= 0) & (codes <= SENSOR_MAX)).all(-1)
    codes[bad] = MISSING
    return codes.astype(np.int16)


def dequantize(codes: np.ndarray) -> np.ndarray:
    """12-bit codes back to sensor units, NaN for MISSING, ready for correction and triangulation."""
    uv = np.asarray(codes).astype(np.float64)
    uv[(np.asarray(codes) == MISSING).any(-1)] = np.nan
    return uv


@dataclass(frozen=True, eq=False)
class Lut:
    """A camera's correction table: `du`, `dv` (nodes, nodes) are what to add to an observed spot at
    each node of a regular grid over the sensor (row = v, column = u) to make it obey the pinhole."""

    du: np.ndarray
    dv: np.ndarray

    @property
    def nodes(self) -> int:
        return int(self.du.shape[0])

    @property
    def step(self) -> float:
        return SENSOR_MAX / (self.nodes - 1)

    @cached_property
    def table(self) -> np.ndarray:
        """(nodes * nodes, 2): du and dv side by side, row-major by v then u, for `correct`'s lookups."""
        return np.stack([self.du, self.dv], -1).reshape(-1, 2)


@dataclass(frozen=True, eq=False)
class Rig:
    """Cameras in a fixed order; `luts` and `rms` (calibration reprojection RMS per camera, sensor
    units) are empty for a designed rig and one per camera for a calibrated one."""

    cameras: tuple[Camera, ...]
    luts: tuple[Lut, ...] = ()
    rms: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        if not names or len(set(names)) != len(names):
            raise ValueError("a rig needs cameras with distinct names")
        if len(self.luts) not in (0, len(names)) or len(self.rms) not in (0, len(names)):
            raise ValueError("a rig has a lookup table and an RMS for every camera or for none")

    @property
    def depth_axis(self) -> np.ndarray:
        """The mean viewing direction: the axis along which triangulation is least certain."""
        axis = np.sum([c.R[2] for c in self.cameras], axis=0)
        return axis / np.linalg.norm(axis)

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (..., 3) through every camera: (C, ..., 2) sensor units, NaN where unseen."""
        return np.stack([c.project(points) for c in self.cameras])


def default_rig() -> Rig:
    """The virtual rig the simulator films through: two cameras 3 m in front of the origin (+X, where a
    performer faces), 2.6 m apart and 1.8 m up, converging on a point 1 m above the origin (3.4 m
    away). Both see the whole of a 1.9 m figure anywhere in the central 2 m x 2 m of the floor, 97%
    of a 2.5 m square and 64% of a 4 m one: a wider view or a shorter baseline would cost the 12-bit
    sensor its millimetre (docs/calibration.md). The non-linearity is of the size a 1983 lens and
    photodiode gave, some 100 sensor units at the corners."""
    target = (0.0, 0.0, 1.0)
    return Rig((
        Camera.looking_at("left", (3.0, -1.3, 1.8), target, 3600.0, (2061.0, 2031.0), (-0.06, 0.012, 3e-4, -2e-4)),
        Camera.looking_at("right", (3.0, 1.3, 1.8), target, 3620.0, (2036.0, 2058.0), (-0.05, 0.008, -2e-4, 1e-4)),
    ))


def to_json(rig: Rig) -> str:
    """rig.json text: keys in a fixed order, floats written exactly, a lookup-table row per line."""
    cameras: list[dict[str, Any]] = []
    for i, cam in enumerate(rig.cameras):
        entry: dict[str, Any] = {
            "name": cam.name, "focal": cam.focal, "principal": list(cam.principal),
            "rotation": [list(row) for row in cam.rotation], "position": list(cam.position),
            "distortion": list(cam.distortion),
        }
        if rig.luts:
            entry["rms"] = rig.rms[i]
            entry["lut"] = {"nodes": rig.luts[i].nodes, "du": rig.luts[i].du.tolist(), "dv": rig.luts[i].dv.tolist()}
        cameras.append(entry)
    doc = {"format": FORMAT, "version": VERSION, "sensor_max": SENSOR_MAX, "cameras": cameras}
    return _emit(doc, 0) + "\n"


def from_json(text: str, where: str = "rig.json") -> Rig:
    """Parse and check rig.json text; every problem is a RigError naming `where`. Each entry's type
    is checked before it is used, so a hand-edited or damaged file fails here, saying where, not as
    a TypeError (or a number read out of a string) somewhere in the solver."""
    try:
        doc = json.loads(text)
    except RecursionError:  # "cameras": [[[[...]]]] 100,000 deep: the decoder recurses once a level
        raise RigError(f"{where}: not JSON that can be read (its lists or objects nest too deeply)") from None
    except ValueError as exc:  # JSONDecodeError, and an integer of more than 4,300 digits
        raise RigError(f"{where}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise RigError(f"{where}: not a rig file (no 'format' = '{FORMAT}' entry)")
    if doc.get("version") != VERSION:
        raise RigError(f"{where}: rig format version {_shown(doc.get('version'))} is not supported "
                       f"(this is version {VERSION})")
    if doc.get("sensor_max") != SENSOR_MAX or not isinstance(doc.get("cameras"), list):
        raise RigError(f"{where}: needs sensor_max {SENSOR_MAX} and a list of cameras")
    cameras, luts, rms = [], [], []
    for i, entry in enumerate(doc["cameras"]):
        try:
            if not isinstance(entry, dict):
                raise ValueError(f"expected an object, got {_shown(entry)}")
            rows = entry["rotation"]
            if not isinstance(rows, list) or len(rows) != 3:
                raise ValueError("rotation must be 3 rows of 3 numbers")
            if not isinstance(entry["name"], str):
                raise ValueError(f"'name' must be text, got {_shown(entry['name'])}")
            cameras.append(Camera(
                entry["name"], _number(entry["focal"], "focal"), _floats(entry["principal"], 2),  # type: ignore[arg-type]
                as_mat3(_floats(row, 3) for row in rows), as_vec3(_floats(entry["position"], 3)),
                _floats(entry["distortion"], 4),  # type: ignore[arg-type]
            ))
            if "lut" in entry:
                luts.append(_lut(entry["lut"]))
                rms.append(_number(entry["rms"], "rms"))
        except (KeyError, TypeError, ValueError) as exc:
            raise RigError(f"{where}: camera {i}: {exc}") from None
    try:
        return Rig(tuple(cameras), tuple(luts), tuple(rms))
    except ValueError as exc:
        raise RigError(f"{where}: {exc}") from None


def _lut(lut: Any) -> Lut:
    """A camera's `lut` entry: `nodes` an integer in 2..MAX_LUT_NODES, `du` and `dv` that many rows of
    that many finite numbers. ValueError otherwise."""
    if not isinstance(lut, dict):
        raise ValueError(f"lut must be an object, got {_shown(lut)}")
    nodes = lut["nodes"]
    if not _is_int(nodes) or not 2 <= nodes <= MAX_LUT_NODES:
        raise ValueError(f"lut needs a whole number of nodes (2..{MAX_LUT_NODES}), got {_shown(nodes)}")
    tables = []
    for key in ("du", "dv"):
        rows = lut[key]
        if not isinstance(rows, list) or len(rows) != nodes or not all(isinstance(r, list) and len(r) == nodes
                                                                       for r in rows):
            raise ValueError(f"lut needs du and dv of {nodes} x {nodes} nodes (2..{MAX_LUT_NODES})")
        try:
            table = np.array(rows)  # numbers give an int or float array; text, null or 2**70 do not
        except (ValueError, TypeError, OverflowError):
            table = np.array(())
        if table.shape != (nodes, nodes) or table.dtype.kind not in "iuf":
            raise ValueError(f"lut {key} must hold only numbers")
        table = table.astype(np.float64)
        if not np.isfinite(table).all():
            raise ValueError("lut holds a value that is not finite")
        tables.append(table)
    return Lut(tables[0], tables[1])


def save_rig(path: Path, rig: Rig) -> None:
    write_text_atomic(Path(path), to_json(rig))


def load_rig(path: Path) -> Rig:
    """Read and check rig.json: a regular file (links followed) of at most MAX_RIG_BYTES, in UTF-8
    (core.inputs), so a FIFO or /dev/zero named as a calibration is refused, not waited on."""
    try:
        data = read_bounded(path, MAX_RIG_BYTES)
    except InputError as exc:
        raise RigError(f"{path}: cannot read ({exc.reason})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise RigError(f"{path}: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    return from_json(text, str(path))


def _floats(values: Any, count: int) -> tuple[float, ...]:
    if not isinstance(values, list) or len(values) != count:
        raise ValueError(f"expected a list of {count} numbers, got {_shown(values)}")
    return tuple(_number(v, "a list's item") for v in values)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value: Any, what: str) -> float:
    """A JSON number as a finite float; ValueError for text, true, null, a list, NaN or 1e999."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ValueError(f"{what} must be a number, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer literal of more digits than a float holds
        raise ValueError(f"{what} is too large: {_shown(value)}") from None
    if not np.isfinite(number):
        raise ValueError(f"{what} must be finite, got {_shown(value)}")
    return number


def _shown(value: Any) -> str:
    """A value from the file in a message: short, and never the repr of a nested container (which
    could be a megabyte long, or nest deep enough that repr itself recurses too far)."""
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if value is None:
        return "null"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        return f"an integer of some {int(value.bit_length() * 0.30103) + 1} digits"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _emit(value: Any, depth: int) -> str:
    """JSON with nested containers one item per line and flat lists on one line, so diffs stay small."""
    pad, close = "  " * (depth + 1), "  " * depth
    if isinstance(value, dict):
        items = [f"{pad}{json.dumps(k)}: {_emit(v, depth + 1)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + close + "}"
    if isinstance(value, list) and value and isinstance(value[0], dict | list):
        return "[\n" + ",\n".join(pad + _emit(v, depth + 1) for v in value) + "\n" + close + "]"
    return json.dumps(value, allow_nan=False)
