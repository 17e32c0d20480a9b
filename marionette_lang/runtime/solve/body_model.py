"""A body as the whole-body solver's parameter vector, with forward kinematics and analytic Jacobians.

The parameters of one frame are the root translation (3) followed by every joint angle that can
move: an axis whose limits are one value (`limit x 0deg..0deg`) is held at it, and a free
zero-length segment hanging alone from a free zero-length parent (std.human's center_hip under the
root) keeps its rest angles, because the parent's rotation already carries everything below it
(the per-segment solver makes the same choice, docs/solver.md). Positions come from the runtime's
own forward kinematics (`fk`), so the fit is of exactly the map the rest of the runtime draws.

A marker rides on a segment at a fixed offset in that segment's frame. Turning joint angle `a` of
segment `s` turns everything below `s` about the world axis `u` of that angle through `s`'s origin
`o`, clockwise (SPEC section 5), so a marker at `p` moves by `-u x (p - o)` per radian: with the
axes of `Rz(z) Ry(y) Rx(x)` read intrinsically, `u` is the parent's z for z, the parent's frame
turned by `Rz(z)` for y, and the segment's own x for x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.rotations import euler_matrices
from marionette_lang.runtime.skeleton import Skeleton, skeleton

Limits = tuple[tuple[tuple[float, float] | None, ...], ...]  # per segment, per axis, as Segment.limits
_ONE_VALUE = 1e-12  # radians: a limit range this narrow holds its axis


@dataclass(frozen=True, eq=False)
class Model:
    """What fitting needs of a body, found once per solve."""

    skel: Skeleton
    joint: np.ndarray  # (S,) the joint index of each segment
    parent: np.ndarray  # (S,) parent segment, -1 for the root
    base: np.ndarray  # (S, 3) angles of the axes that are not parameters (held value or rest)
    seg: np.ndarray  # (N,) segment of each angle parameter
    axis: np.ndarray  # (N,) its axis, 0 1 2 for x y z
    lo: np.ndarray  # (N,) limits, -inf / +inf where unbounded
    hi: np.ndarray  # (N,)
    locks: tuple[tuple[int, int, float], ...]  # (parameter held at 0, condition parameter, threshold)

    @property
    def size(self) -> int:
        """Parameters per frame: the root translation and the angles."""
        return 3 + len(self.seg)


def model(body: Body, limits: Limits | None = None) -> Model:
    """The parameterisation of `body`; `limits` replaces the body's own (same layout as Segment.limits)."""
    segs = body.segments
    lims = limits if limits is not None else tuple(s.limits for s in segs)
    if len(lims) != len(segs) or any(len(axes) != 3 for axes in lims):
        raise ValueError(f"limits must give 3 axes for each of the {len(segs)} segments of `{body.name}`")
    lo = np.array([[-np.inf if r is None else r[0] for r in axes] for axes in lims], dtype=np.float64)
    hi = np.array([[np.inf if r is None else r[1] for r in axes] for axes in lims], dtype=np.float64)
    if (lo > hi).any():
        raise ValueError("a limit's low end lies above its high end")
    held = np.isfinite(lo) & (hi - lo <= _ONE_VALUE)
    base = np.array([s.rest for s in segs], dtype=np.float64)
    base[held] = lo[held]
    children = np.bincount([s.parent for s in segs if s.parent >= 0], minlength=len(segs))
    for i, s in enumerate(segs):  # a free zero-length link alone under a free zero-length one: redundant
        p = s.parent
        if (p >= 0 and s.length == 0 and segs[p].length == 0 and children[p] == 1
                and not held[i].any() and not held[p].any()):
            held[i] = True
    for i, s in enumerate(segs):  # a lock whose condition is a held value that fails holds its axis at 0
        if s.lock is not None and held[i, s.lock.cond_axis] and not base[i, s.lock.cond_axis] > s.lock.threshold:
            held[i, s.lock.axis] = True
            base[i, s.lock.axis] = 0.0
    seg, axis = np.nonzero(~held)
    index = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(seg, axis, strict=True))}
    locks = tuple((index[(i, s.lock.axis)], index[(i, s.lock.cond_axis)], float(s.lock.threshold))
                  for i, s in enumerate(segs)
                  if s.lock is not None and (i, s.lock.axis) in index and (i, s.lock.cond_axis) in index)
    # The segments alone (no end joints: no marker rides on one), in body order, parents first.
    full = skeleton(body)
    segment_joints = full.segment_joints
    skel = Skeleton(tuple(full.paths[j] for j in segment_joints),
                    np.array([s.parent for s in segs], dtype=np.int64), np.arange(len(segs), dtype=np.int64),
                    full.offsets[segment_joints], full.lengths)
    joint = np.arange(len(segs), dtype=np.int64)
    return Model(skel, joint, np.array([s.parent for s in segs], dtype=np.int64), base, seg, axis,
                 lo[seg, axis], hi[seg, axis], locks)


def pack(m: Model, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    """(B, S, 3) angles and (B, 3) root translations -> (B, N) parameters."""
    return np.concatenate([root_at, angles[:, m.seg, m.axis]], axis=1)


def unpack(m: Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B, N) parameters -> (B, S, 3) segment angles and (B, 3) root translations."""
    angles = np.repeat(m.base[None], len(q), axis=0)
    angles[:, m.seg, m.axis] = q[:, 3:]
    return angles, q[:, :3]


def project(m: Model, q: np.ndarray) -> np.ndarray:
    """Parameters held to their limits, and each lock kept as `curves.hold_limits` keeps it: where the
    condition fails, the locked angle is 0. In place; returns `q`."""
    np.clip(q[:, 3:], m.lo, m.hi, out=q[:, 3:])
    for a, c, threshold in m.locks:
        q[:, 3 + a] = np.where(q[:, 3 + c] > threshold, q[:, 3 + a], 0.0)
    return q


def frames(m: Model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World rotations (B, S, 3, 3), origins (B, S, 3) of every segment, and the segment angles (B, S, 3)."""
    angles, root_at = unpack(m, q)
    world = world_transforms(m.skel, local_transforms(m.skel, joint_angles(m.skel, angles), root_at))
    at = world[:, m.joint]
    return at[..., :3, :3], at[..., :3, 3], angles


def positions(rot: np.ndarray, origin: np.ndarray, segments: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(B, M, 3) world positions of markers riding on `segments` at `offsets` (M, 3) in their frames."""
    return np.einsum("bmij,mj->bmi", rot[:, segments], offsets) + origin[:, segments]


@dataclass(frozen=True, eq=False)
class Coupling:
    """Which parameter moves which marker. Pair p couples marker `marker[p]` to parameter `param[p]`:
    the three translations move every marker, an angle every marker on its segment or below. A
    frame's Jacobian is found as one 3-vector per pair, about a third of the dense matrix for
    std.human."""

    marker: np.ndarray  # (P,) translation pairs first (3 per marker, parameters 0 1 2), then the angles'
    param: np.ndarray  # (P,) index into the parameters
    shift: int  # pairs before the first angle pair


def coupling(m: Model, segments: np.ndarray) -> Coupling:
    count = len(m.parent)
    above = np.zeros((count, count), dtype=bool)  # above[s, a]: a is s or an ancestor of s
    for s in range(count):
        a = s
        while a >= 0:
            above[s, a] = True
            a = int(m.parent[a])
    markers = len(segments)
    angle_marker, angle_param = np.nonzero(above[segments][:, m.seg])
    marker = np.concatenate([np.repeat(np.arange(markers), 3), angle_marker]).astype(np.int64)
    param = np.concatenate([np.tile(np.arange(3), markers), 3 + angle_param]).astype(np.int64)
    return Coupling(marker, param, 3 * markers)


def jacobian(m: Model, c: Coupling, rot: np.ndarray, origin: np.ndarray, angles: np.ndarray,
             points: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(B, P, 3) derivative of each pair's marker position (B, M, 3) by its parameter, scaled by the
    marker's `weight` (B, M)."""
    count = len(rot)
    parent_rot = np.where((m.parent >= 0)[None, :, None, None], rot[:, np.maximum(m.parent, 0)], np.eye(3))
    axes = np.empty((count, len(m.seg), 3))
    for a in range(3):
        at = np.flatnonzero(m.axis == a)
        if not len(at):
            continue
        s = m.seg[at]
        if a == 2:  # the parent's z
            axes[:, at] = parent_rot[:, s][..., 2]
        elif a == 1:  # the parent's frame turned by Rz(z): its y
            zs = np.zeros((count, len(s), 3))
            zs[..., 2] = angles[:, s, 2]
            axes[:, at] = (parent_rot[:, s] @ euler_matrices(zs))[..., 1]
        else:  # the segment's own x
            axes[:, at] = rot[:, s][..., 0]
    k = c.shift
    pm, pa = c.marker[k:], c.param[k:] - 3
    u = axes[:, pa]  # (B, P, 3)
    d = points[:, pm] - origin[:, m.seg[pa]]
    out = np.empty((count, len(c.marker), 3))
    out[:, :k] = weight[:, c.marker[:k], None] * _UNIT[c.param[:k]]
    w = weight[:, pm]
    # -u x d, clockwise angles
    out[:, k:, 0] = (d[..., 1] * u[..., 2] - d[..., 2] * u[..., 1]) * w
    out[:, k:, 1] = (d[..., 2] * u[..., 0] - d[..., 0] * u[..., 2]) * w
    out[:, k:, 2] = (d[..., 0] * u[..., 1] - d[..., 1] * u[..., 0]) * w
    return out


_UNIT = np.eye(3)


def normal_equations(m: Model, c: Coupling, jac: np.ndarray, residual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J^T J (B, N, N) and J^T r (B, N) from the pairs' Jacobian (B, P, 3) and residuals (B, M, 3).

    The pairs are laid into the dense (B, N, 3M) transpose and multiplied by BLAS: on std.human that
    beats summing the products of pairs of pairs, which are fewer but gathered."""
    count, markers = len(jac), residual.shape[1]
    dense = np.zeros((count, m.size * markers, 3))
    dense[:, c.param * markers + c.marker] = jac
    rows = dense.reshape(count, m.size, 3 * markers)
    normal = rows @ rows.transpose(0, 2, 1)
    grad = (rows @ residual.reshape(count, 3 * markers, 1))[..., 0]
    return normal, grad
