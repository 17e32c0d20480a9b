"""Subject calibration: a subject's segment lengths and every marker's offset, fitted to a trial.

Issue 14, item 2, the step OpenSim calls scaling. The lengths (one scale factor per group of
segments, `subject_groups`), the markers' offsets in their segments' frames and the pose of every
frame are fitted together by one least-squares problem, as AddBiomechanics does: the offsets and
lengths are shared by all frames, the poses are each frame's own. Levenberg-Marquardt on the
runtime's own forward kinematics and the whole-body solver's analytic Jacobians (`body_model`); the
shared parameters are solved through the Schur complement of the per-frame pose blocks, as bundle
adjustment does. With the poses held, a marker's position is linear in its offset and in the
lengths above it, so those Jacobian columns are exact.

What markers cannot show is held by priors (docs/subject-calibration.md): the offsets toward the
nominal ones (their along-bone part scaled with the segment), the lengths toward the body's, and the
angles of the frames named `static` toward the rest pose, the pose the subject was asked to stand in.
The last fixes the segment frames that no joint pins, such as a free head's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.solve.body_model import Limits, Model, coupling, frames, jacobian, model, pack, positions
from marionette_lang.runtime.solve.body_model import project as hold
from marionette_lang.runtime.solve.subject_groups import scale_groups, scaled, with_lengths
from marionette_lang.runtime.solve.whole_body import Markers, fit_markers

OFFSET_PRIOR = 1e-2  # per marker: the pull toward its nominal offset, as a fraction of one frame's sighting
LENGTH_PRIOR = 1e-3  # per segment: the pull toward its nominal length, likewise
POSE_PRIOR = 1e-3  # m^2 per rad^2: the pull of a static frame's angles toward the rest pose
ITERATIONS = 60
TOLERANCE = 1e-10  # done when a step lowers the cost by less than this fraction


@dataclass(frozen=True, eq=False)
class SubjectFit:
    """The fitted subject, the trial's poses and the residual report (OpenSim's: per marker RMS and max)."""

    body: Body  # the body with the fitted lengths; its root stands as high as before (`scaled`)
    scales: np.ndarray  # (S,) fitted length / nominal length (1 for a zero-length segment)
    groups: tuple[tuple[str, ...], ...]  # the segments sharing each scale factor
    group_scales: np.ndarray  # (G,)
    group_sd: np.ndarray  # (G,) standard deviation of each factor, from the fit's curvature and residual
    markers: Markers  # the fitted offsets (segments, weights and names as given)
    offset_sd: np.ndarray  # (M,) metres: each offset's largest coordinate standard deviation
    angles: np.ndarray  # (F, S, 3) radians: the trial's poses
    root_at: np.ndarray  # (F, 3) metres
    residuals: np.ndarray  # (F, M) metres from each seen marker to its fitted place, NaN where unseen
    marker_rms: np.ndarray  # (M,) over the frames that saw it
    marker_max: np.ndarray  # (M,)
    frame_rms: np.ndarray  # (F,)
    rms: float
    max: float
    iterations: int


@dataclass(frozen=True, eq=False)
class _Problem:
    body: Body
    limits: Limits | None
    structure: Model  # parameters and limits; the lengths come from each state
    segments: np.ndarray  # (M,)
    observed: np.ndarray  # (F, M, 3), 0 where unseen
    sw: np.ndarray  # (F, M) sqrt(weight), 0 where unseen
    nominal: np.ndarray  # (S,) lengths
    member: np.ndarray  # (S,) scale group, -1 for none
    count: int  # groups
    pull: np.ndarray  # (M, S, G): marker k's position moves with group g through segment a above it
    prior: np.ndarray  # (M, 3) nominal offsets
    static: np.ndarray  # (F,) frames that stand in the rest pose
    rest: np.ndarray  # (N,) the rest pose's parameters
    posed: np.ndarray  # (N,) parameters the pose prior pulls: every angle below the root
    weights: tuple[float, float, float]  # offset, length, pose priors


def calibrate_subject(body: Body, markers: Markers, trial: np.ndarray, *, static: Sequence[int] | np.ndarray = (0,),
                      grouping: str | Mapping[str, str] = "segment", symmetric: bool = False,
                      offset_prior: float = OFFSET_PRIOR, length_prior: float = LENGTH_PRIOR,
                      pose_prior: float = POSE_PRIOR, limits: Limits | None = None,
                      iterations: int = ITERATIONS) -> SubjectFit:
    """Fit `body`'s lengths and `markers`' offsets to `trial` (F, M, 3) skeleton-space positions, NaN unseen.

    The trial should hold the subject standing in the rest pose (the frames `static`) and a short
    functional part where every joint moves: the motion is what separates a marker's offset along a
    bone from the bone's length. `grouping` and `symmetric` say which segments share a scale factor
    (`subject_groups.scale_groups`); the priors are weights (module constants)."""
    obs = np.asarray(trial, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[1:] != (len(markers), 3) or not len(obs):
        raise ValueError(f"the trial must be (frames >= 1, {len(markers)}, 3), not {obs.shape}")
    if min(offset_prior, length_prior, pose_prior) <= 0 or not all(map(math.isfinite, (offset_prior, length_prior,
                                                                                       pose_prior))):
        raise ValueError("the priors must be finite and > 0: each holds what the markers cannot show")
    stand = np.zeros(len(obs), dtype=bool)
    stand[np.asarray(static, dtype=np.int64)] = True
    member, groups = scale_groups(body, markers.segments, markers.weights, grouping, symmetric)
    segs = body.segments
    above = np.zeros((len(segs), len(segs)), dtype=bool)  # above[s, a]: a is a strict ancestor of s
    for s, seg in enumerate(segs):
        p = seg.parent
        while p >= 0:
            above[s, p] = True
            p = segs[p].parent
    onehot = (member[:, None] == np.arange(len(groups))[None]).astype(np.float64)
    m = model(body, limits)
    seen = np.isfinite(obs).all(axis=-1)
    rest = pack(m, np.array([[s.rest for s in segs]]), np.zeros((1, 3)))[0]
    problem = _Problem(body, limits, m, markers.segments, np.where(seen[..., None], obs, 0.0),
                       np.sqrt(markers.weights)[None] * seen, np.array([s.length for s in segs]), member,
                       len(groups), above[markers.segments][..., None] * onehot[None], markers.offsets, stand,
                       rest, np.r_[np.zeros(3, bool), m.seg != 0], (offset_prior, length_prior, pose_prior))
    start = fit_markers(body, markers, obs, limits=limits)
    q = pack(m, start.angles, start.root_at)
    shape = np.r_[np.ones(len(groups)), markers.offsets.reshape(-1)]
    q, shape, done = _descend(problem, q, shape, iterations)
    return _result(problem, markers, groups, q, shape, done)


def _lengths(pb: _Problem, shape: np.ndarray) -> np.ndarray:
    return pb.nominal * np.where(pb.member >= 0, shape[np.maximum(pb.member, 0)], 1.0)


def _prior_rows(pb: _Problem, shape: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The offset and length priors as linear residual rows: Jacobian (R, P) and residual (R,)."""
    g, mk = pb.count, len(pb.segments)
    wo, wl, _ = (math.sqrt(w) for w in pb.weights)
    offsets = shape[g:].reshape(mk, 3)
    grp = pb.member[pb.segments]
    along = np.where(grp >= 0, shape[np.maximum(grp, 0)], 1.0)
    target = pb.prior * np.c_[np.ones((mk, 2)), along]
    jac_o = np.zeros((3 * mk, g + 3 * mk))
    jac_o[:, g:] = wo * np.eye(3 * mk)
    has = np.flatnonzero(grp >= 0)
    jac_o[3 * has + 2, grp[has]] = -wo * pb.prior[has, 2]
    fitted = np.flatnonzero(pb.member >= 0)
    jac_l = np.zeros((len(fitted), g + 3 * mk))
    jac_l[np.arange(len(fitted)), pb.member[fitted]] = wl * pb.nominal[fitted]
    res_l = wl * (_lengths(pb, shape) - pb.nominal)[fitted]
    return np.r_[jac_o, jac_l], np.r_[wo * (offsets - target).reshape(-1), res_l]


def _state(pb: _Problem, q: np.ndarray, shape: np.ndarray) -> tuple[Model, tuple[np.ndarray, ...], np.ndarray]:
    """The model at `shape`'s lengths, its frames at `q`, and the weighted data residuals (F, M, 3)."""
    m = model(with_lengths(pb.body, _lengths(pb, shape)), pb.limits)
    rot, origin, angles = frames(m, q)
    points = positions(rot, origin, pb.segments, shape[pb.count:].reshape(-1, 3))
    return m, (rot, origin, angles, points), pb.sw[..., None] * (points - pb.observed)


def _cost(pb: _Problem, q: np.ndarray, shape: np.ndarray, r: np.ndarray) -> float:
    _, prior = _prior_rows(pb, shape)
    off = (q - pb.rest)[pb.static][:, pb.posed]
    return float((r * r).sum() + (prior * prior).sum() + pb.weights[2] * (off * off).sum())


def _linearise(pb: _Problem, q: np.ndarray, shape: np.ndarray) -> tuple[float, tuple[np.ndarray, ...]]:
    """The cost and the normal equations: pose blocks U (F, N, N), couplings W (F, N, P), the shared
    block V (P, P), and the gradients a (F, N) and b (P,)."""
    m, (rot, origin, angles, points), r = _state(pb, q, shape)
    frames_, mk, n, g = len(q), len(pb.segments), m.size, pb.count
    pairs = coupling(m, pb.segments)
    dense = np.zeros((frames_, n * mk, 3))
    dense[:, pairs.param * mk + pairs.marker] = jacobian(m, pairs, rot, origin, angles, points, pb.sw)
    at = dense.reshape(frames_, n, 3 * mk)  # the pose Jacobian, transposed
    b_full = np.zeros((frames_, mk, 3, g + 3 * mk))
    reach = pb.nominal[None, :, None] * rot[..., :, 2]  # (F, S, 3): a unit scale's shift of what hangs below
    b_full[..., :g] = pb.sw[..., None, None] * np.einsum("kag,fai->fkig", pb.pull, reach)
    cols = g + 3 * np.arange(mk)
    for j in range(3):  # d position / d offset is the segment's rotation
        b_full[:, np.arange(mk), :, cols + j] = (pb.sw[..., None] * rot[:, pb.segments][..., j]).transpose(1, 0, 2)
    b_full = b_full.reshape(frames_, 3 * mk, -1)
    flat_r = r.reshape(frames_, 3 * mk)
    u = at @ at.transpose(0, 2, 1)
    a = np.einsum("fnr,fr->fn", at, flat_r)
    w = at @ b_full
    v = np.einsum("frp,frq->pq", b_full, b_full)
    b = np.einsum("frp,fr->p", b_full, flat_r)
    jac_p, res_p = _prior_rows(pb, shape)
    v += jac_p.T @ jac_p
    b += jac_p.T @ res_p
    idx = np.flatnonzero(pb.posed)
    for f in np.flatnonzero(pb.static):
        u[f, idx, idx] += pb.weights[2]
        a[f, idx] += pb.weights[2] * (q[f, idx] - pb.rest[idx])
    return _cost(pb, q, shape, r), (u, w, v, a, b)


def _frozen(m: Model, q: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """(F, N) pose parameters a step leaves alone: on a bound the descent pushes against, or held at 0
    by a lock whose condition fails (the whole-body solver's rule)."""
    out = np.zeros(q.shape, dtype=bool)
    out[:, 3:] = ((q[:, 3:] <= m.lo + 1e-12) & (grad[:, 3:] > 0)) | ((q[:, 3:] >= m.hi - 1e-12) & (grad[:, 3:] < 0))
    for lock, cond, threshold in m.locks:
        out[:, 3 + lock] |= ~(q[:, 3 + cond] > threshold)
    return out


def _step(m: Model, q: np.ndarray, system: tuple[np.ndarray, ...], damping: float) -> tuple[np.ndarray, np.ndarray]:
    """The damped Gauss-Newton step of poses (F, N) and shared parameters (P,) by the Schur complement."""
    u, w, v, a, b = (x.copy() for x in system)
    frozen = _frozen(m, q, a)
    u[frozen[:, :, None] | frozen[:, None, :]] = 0.0
    w[frozen] = 0.0
    a[frozen] = 0.0
    diag_u = np.einsum("fnn->fn", u)
    diag_u += np.where(frozen, 1.0, damping * np.maximum(diag_u, 1e-9))
    np.einsum("pp->p", v)[:] += damping * np.maximum(np.diag(v), 1e-9)
    solved = np.linalg.solve(u, np.concatenate([w, a[..., None]], axis=2))  # U^-1 [W a]
    schur = v - np.einsum("fnp,fnq->pq", w, solved[..., :-1])
    rhs = -b + np.einsum("fnp,fn->p", w, solved[..., -1])
    d_shape = np.linalg.solve(schur, rhs)
    d_q = -(solved[..., -1] + solved[..., :-1] @ d_shape)
    return d_q, d_shape


def _descend(pb: _Problem, q: np.ndarray, shape: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Levenberg-Marquardt over poses and shared parameters together, each step's poses held to the limits."""
    cost, system = _linearise(pb, q, shape)
    damping, done = 1e-3, 0
    for done in range(1, iterations + 1):  # noqa: B007 (the count is reported)
        d_q, d_shape = _step(pb.structure, q, system, damping)
        trial_q, trial_shape = hold(pb.structure, q + d_q), shape + d_shape
        t_cost, t_system = _linearise(pb, trial_q, trial_shape)
        if t_cost < cost:
            small = cost - t_cost <= TOLERANCE * cost
            q, shape, cost, system = trial_q, trial_shape, t_cost, t_system
            damping = max(damping / 3, 1e-9)
            if small:
                break
        else:
            damping *= 4
            if damping > 1e8:
                break
    return q, shape, done


def _result(pb: _Problem, markers: Markers, groups: tuple[tuple[str, ...], ...], q: np.ndarray,
            shape: np.ndarray, done: int) -> SubjectFit:
    """The fit, its residual report and the shared parameters' standard deviations."""
    m, (_, _, angles, points), r = _state(pb, q, shape)
    _, (u, w, v, a, _) = _linearise(pb, q, shape)
    frozen = _frozen(m, q, a)
    u[frozen[:, :, None] | frozen[:, None, :]] = 0.0
    w[frozen] = 0.0
    diag = np.einsum("fnn->fn", u)
    # A pose parameter no marker sees in a frame (an unmarked leg's) has no curvature and no coupling
    # to the shared parameters: a unit pivot leaves the Schur complement exact and U invertible.
    diag[:] += frozen | (np.abs(diag) <= 1e-12)
    schur = v - np.einsum("fnp,fnq->pq", w, np.linalg.solve(u, w))
    seen = pb.sw > 0
    dof = max(1, 3 * int(seen.sum()) - len(shape) - int((~frozen).sum()))
    cov = np.linalg.pinv(schur) * float((r * r).sum()) / dof
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    g = pb.count
    dist = np.where(seen, np.linalg.norm(points - pb.observed, axis=-1), np.nan)
    sq = np.where(seen, dist * dist, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        marker_rms = np.sqrt(sq.sum(axis=0) / seen.sum(axis=0))
        frame_rms = np.sqrt(sq.sum(axis=1) / seen.sum(axis=1))
    total = int(seen.sum())
    lengths = _lengths(pb, shape)
    fitted = Markers(markers.segments, shape[g:].reshape(-1, 3), markers.weights, markers.names)
    return SubjectFit(scaled(pb.body, lengths), np.where(pb.nominal > 0, lengths / np.where(pb.nominal > 0,
                      pb.nominal, 1.0), 1.0), groups, shape[:g].copy(), sd[:g], fitted,
                      sd[g:].reshape(-1, 3).max(axis=1), angles, q[:, :3].copy(), dist, marker_rms,
                      np.where(seen.any(axis=0), np.where(seen, dist, -1.0).max(axis=0), np.nan),
                      frame_rms, math.sqrt(float(sq.sum()) / max(total, 1)) if total else math.nan,
                      float(np.nanmax(dist)) if total else math.nan, done)
