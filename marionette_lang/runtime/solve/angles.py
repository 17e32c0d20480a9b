"""Closed-form angles from one observed direction.

Every function works on all frames at once: `d` is (3, F) unit directions in the parent's frame
moved to the proximal joint (`T(0, 0, length(parent))`), angles are (3, F) rows (x, y, z) in SPEC
section 5's convention, where `Rz(z) Ry(y) Rx(x) (0, 0, 1)` is

    (-sin y cos x,  sin x,  cos y cos x)  turned by `Rz(z)`, which takes (a, b) to angle(a, b) - z.

Rotations come from the cosines and sines the direction gives, without further trigonometry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from marionette_lang.runtime.solve.branch import excess, second
from marionette_lang.runtime.solve.plan import HELD, HINGE, Step
from marionette_lang.runtime.solve.rows import PI_, angle_rows, clip1, one, rotation_rows, select, some

TINY = 1e-12  # below this a direction's component carries no angle
Rows = Callable[[np.ndarray], np.ndarray]  # (F,) bool, True for the second branch -> (3, 3, F)
Judge = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
OTHERS = ((1, 2), (0, 2), (0, 1))  # the axes besides x, y, z
SIGNS = np.array([[1.0], [-1.0]])  # the two branches of a direction, as rows


class Turn:
    """A segment's solved angles and the rotation they make, for all frames (or one, to broadcast).

    The rotation is built only when asked for: leaves and look-aheads never need it. (A plain
    slot, not functools.cached_property, whose lock costs a one-frame step more than the lookup.)
    """

    __slots__ = ("_make", "_rows", "angles")

    def __init__(self, angles: np.ndarray, make: Callable[[], np.ndarray]) -> None:
        self.angles = angles  # (3, F) or (3, 1)
        self._make = make  # -> (3, 3, F) or (3, 3, 1) Rz(z) Ry(y) Rx(x)
        self._rows: np.ndarray | None = None

    @property
    def rows(self) -> np.ndarray:
        if self._rows is None:
            self._rows = self._make()
        return self._rows

    @staticmethod
    def fixed(angles: np.ndarray) -> Turn:
        """The same angles at every frame."""
        a = np.asarray(angles, dtype=np.float64)[:, None]
        return Turn(a, lambda: angle_rows(a))


@lru_cache(maxsize=1024)
def still(step: Step, locked: bool = False) -> Turn:
    """The step's rest angles (or its locked ones), built once: read-only, shared by every solve."""
    turn = Turn.fixed(step.lo if locked else step.rest)
    turn.angles.flags.writeable = False
    turn.rows.flags.writeable = False
    return turn


def held(step: Step, d: np.ndarray, axis: int | None = None, value: float = 0.0, judge: Judge | None = None) -> Turn:
    """Aim the segment along `d` with one axis held (`step.held` at `step.value` unless `axis` and
    `value` are given); of the two solutions, the one `second` prefers. `judge` maps the two
    branches' rotations to their children's excess, for `second`'s tie-break (asked only where
    both branches are inside the limits: most frames have none)."""
    axis, value = (step.held, step.value) if axis is None else (axis, value)
    pair, rows = branches(step, d, axis, value)
    frames = d.shape[-1]

    def ties() -> tuple[np.ndarray, np.ndarray]:
        assert judge is not None
        return judge(rows(np.zeros(frames, dtype=bool)), rows(np.ones(frames, dtype=bool)))

    flip = second(step, pair, OTHERS[axis], None if judge is None else ties, exclusive=not step.ambiguous)
    return Turn(select(flip, pair[1], pair[0]), lambda: rows(flip))


def branches(step: Step, d: np.ndarray, axis: int, v: float) -> tuple[np.ndarray, Rows]:
    """The two angle triples (2, 3, F) aiming along `d` with `axis` held at `v`, and the rotation of
    a choice between them."""
    if axis == 2:
        return _held_z(step, d, v)
    # x held: Rz(z) Ry(f) (0, sin v, cos v); y held: Rz(z) Ry(v) Rx(f) e_z. Either way the z component
    # is cos f cos v and the xy part has length^2 sin^2 v + cos^2 v sin^2 f, which gives f; z then
    # turns the xy part q of the unturned direction onto d's.
    frames = d.shape[-1]
    cv, sv, sv2, cv_size, sv_neg = _held_trig(v)
    flat2 = d[0] * d[0] + d[1] * d[1]
    cf = clip1(d[2] / cv)
    sf = np.sqrt(np.maximum(flat2 - sv2, 0.0)) / cv_size
    f = np.arctan2(sf, cf)
    unit = np.sqrt(cf * cf + sf * sf)  # 1 where d is reachable; off it (noise) keep the rotation proper
    cf, sf = cf / unit, sf / unit
    # Both branches at once, as the rows of (2, F) arrays: the second has f (and sin f) negated.
    sf2 = SIGNS * sf
    qx, qy = (-sf2 * cv, sv) if axis == 0 else (sv_neg * cf, sf2)
    dot, crs = qx * d[0] + qy * d[1], qy * d[0] - qx * d[1]  # cos and sin of z, times |q| |d_xy|
    size = np.sqrt(dot * dot + crs * crs)
    bare = size <= TINY * TINY  # |q| |d_xy|: the segment lies along its parent's z, z is free
    if some(bare):
        z = np.where(bare, step.rest[2], np.arctan2(crs, dot))
        cz = np.where(bare, math.cos(step.rest[2]), dot / np.where(bare, 1.0, size))
        sz = np.where(bare, math.sin(step.rest[2]), crs / np.where(bare, 1.0, size))
    else:
        z, cz, sz = np.arctan2(crs, dot), dot / size, crs / size
    angles = np.empty((2, 3, frames))
    angles[:, axis] = v
    angles[:, 1 - axis] = SIGNS * f
    angles[:, 2] = z

    def rows(flip: np.ndarray) -> np.ndarray:
        sin_f, cos_z, sin_z = select(flip, sf2[1], sf2[0]), select(flip, cz[1], cz[0]), select(flip, sz[1], sz[0])
        if axis == 0:
            return rotation_rows(cv, sv, cf, sin_f, cos_z, sin_z, frames)
        return rotation_rows(cf, sin_f, cv, sv, cos_z, sin_z, frames)

    return angles, rows


@lru_cache(maxsize=256)
def _held_trig(v: float) -> tuple[np.ndarray, ...]:
    """cos v (kept off 0), sin v, sin^2 v, |cos v| and -sin v of a held angle, as one-element arrays."""
    cv, sv = math.cos(v), math.sin(v)
    cv = cv if abs(cv) > TINY else math.copysign(TINY, cv)
    return one(cv), one(sv), one(sv * sv), one(abs(cv)), one(-sv)


@lru_cache(maxsize=256)
def _trig(v: float) -> tuple[np.ndarray, np.ndarray]:
    """cos v and sin v as one-element arrays."""
    return one(math.cos(v)), one(math.sin(v))


def _held_z(step: Step, d: np.ndarray, v: float) -> tuple[np.ndarray, Rows]:
    """The thesis's formulas, in the frame turned back by Rz(v)."""
    m = d if v == 0.0 else np.einsum("ji,jf->if", angle_rows(np.array([[0.0], [0.0], [v]]))[:, :, 0], d)
    h = np.sqrt(m[0] * m[0] + m[2] * m[2])
    x = np.arctan2(m[1], h)
    gimbal = h <= TINY  # along +-y: y is free, keep its rest angle
    across = -m[0]
    if some(gimbal):
        safe = np.where(gimbal, 1.0, h)
        y = np.where(gimbal, step.rest[1], np.arctan2(across, m[2]))
        cy = np.where(gimbal, math.cos(step.rest[1]), m[2] / safe)
        sy = np.where(gimbal, math.sin(step.rest[1]), across / safe)
    else:
        y, cy, sy = np.arctan2(across, m[2]), m[2] / h, across / h
    angles = np.empty((2, 3, d.shape[-1]))  # both branches, as in `branches`
    angles[0, 0], angles[0, 1] = x, y
    angles[1, 0], angles[1, 1] = PI_ - x, y + PI_
    angles[:, 2] = v

    def rows(flip: np.ndarray) -> np.ndarray:
        if not some(flip):
            return rotation_rows(h, m[1], cy, sy, *_trig(v), d.shape[-1])
        sign = select(flip, -1.0, 1.0)  # the second branch: cos x, cos y and sin y change sign
        return rotation_rows(sign * h, m[1], sign * cy, sign * sy, *_trig(v), d.shape[-1])

    return angles, rows


def hinge(step: Step, d: np.ndarray) -> Turn:
    """The free angle of a hinge (two axes locked) that comes nearest to aiming it along `d`."""
    axle = _axle(step)
    frames = d.shape[-1]
    angles = np.repeat(axle.angles[:, None], frames, axis=1)
    free = step.held
    if free == 2:  # Rz(z) w = d with w = Ry(y0) Rx(x0) e_z: z turns w's xy part onto d's
        w = axle.turn
        u, v = w[0] * d[0] + w[1] * d[1], w[1] * d[0] - w[0] * d[1]
    else:  # x: (Rz(z0) Ry(y0))^T d = (0, sin x, cos x); y: Rz(z0)^T d = (-sin y cos x0, sin x0, cos y cos x0)
        m = np.einsum("ji,jf->if", axle.turn, d)
        u, v = (m[2], m[1]) if free == 0 else (m[2] * axle.sign, -m[0] * axle.sign)
    size = np.sqrt(u * u + v * v)
    bare = size <= TINY
    if some(bare):
        rest = step.rest[free]
        angles[free] = np.where(bare, rest, np.arctan2(v, u))
        safe = np.where(bare, 1.0, size)
        c, s = np.where(bare, math.cos(rest), u / safe), np.where(bare, math.sin(rest), v / safe)
    else:
        angles[free] = np.arctan2(v, u)
        c, s = u / size, v / size
    trig = list(axle.trig)
    trig[free] = (c, s)
    return Turn(angles, lambda: rotation_rows(*trig[0], *trig[1], *trig[2], frames))


@dataclass(frozen=True, eq=False)
class _Axle:
    """A hinge's constants, found once per step rather than on every call."""

    angles: np.ndarray  # (3,) the locked angles, and the rest angle of the free axis
    turn: np.ndarray  # free z: w = Ry(y0) Rx(x0) e_z, (3,); free x or y: the (3, 3) turn undone from d
    sign: float  # free y: the sign of cos x0
    trig: tuple[tuple[float, float], ...]  # cos and sin of each axis's locked angle (0 where unbounded)


@lru_cache(maxsize=1024)
def _axle(step: Step) -> _Axle:
    x0, y0, z0 = (float(a) if np.isfinite(a) else 0.0 for a in step.lo)
    free = step.held
    if free == 2:
        turn = angle_rows(np.array([[x0], [y0], [0.0]]))[:, 2, 0]
    else:
        turn = angle_rows(np.array([[0.0], [y0 if free == 0 else 0.0], [z0]]))[:, :, 0]
    trig = tuple((math.cos(a), math.sin(a)) for a in (x0, y0, z0))
    return _Axle(np.where(step.locked, step.lo, step.rest), turn, math.copysign(1.0, math.cos(x0)), trig)


def with_judges(steps: tuple[Step, ...]) -> tuple[Step, ...]:
    """Give each ambiguous HELD step its direction-solved children, to break its ties."""
    out = list(steps)
    for i, step in enumerate(steps):
        if step.kind == HELD and _ambiguous(step):
            kids = tuple(c for c in steps if c.parent == i and c.kind in (HELD, HINGE) and c.length > 0
                         and (np.isfinite(c.lo).any() or c.lock is not None))
            out[i] = replace(step, judges=kids, ambiguous=True)
    return tuple(out)


def _ambiguous(step: Step, count: int = 17) -> bool:
    """Whether some pose on a grid inside the limits has its other branch, a different rotation,
    inside them too (std.human's arms: x past 90deg with y near its top, or the mirror of that)."""
    axes = []
    for axis in range(3):
        if axis == step.held:
            axes.append(np.array([step.value]))
        elif np.isfinite(step.lo[axis]):
            axes.append(np.linspace(step.lo[axis], step.hi[axis], count))
        else:
            axes.append(np.linspace(-math.pi, math.pi, count, endpoint=False))
    poses = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
    pair, rows = branches(step, angle_rows(poses)[:, 2], step.held, step.value)
    frames = poses.shape[-1]
    differ = np.abs(rows(np.zeros(frames, dtype=bool)) - rows(np.ones(frames, dtype=bool))).max(axis=(0, 1)) > 1e-6
    out = excess(step, pair)
    return bool(np.any((out[0] <= 1e-6) & (out[1] <= 1e-6) & differ))
