"""The whole-body solver: every joint angle and the root's six degrees of freedom fitted to markers.

Issue 14's inverse kinematics in the manner of OpenSim's: for each frame, a weighted least-squares
fit of the body's pose to every marker seen in that frame, where the per-segment walk down the
tree (`solver`) needs each segment's distal joint. Levenberg-Marquardt on analytic Jacobians of the
runtime's own forward kinematics (`body_model`), with the limits as bounds (each trial step is
projected onto them) and the knee lock rule kept as `curves.hold_limits` keeps it. Frames are warm
started from the frame before: a take is cut into runs solved side by side, so one LM step works
on many frames at once (`_sequence`). docs/whole-body-solver.md is the user's account.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.rotations import matrix_euler
from marionette_lang.runtime.solve.body_model import (
    Coupling,
    Limits,
    Model,
    coupling,
    frames,
    jacobian,
    model,
    normal_equations,
    pack,
    positions,
    project,
    unpack,
)

HOLD = 1e-6  # m^2 per rad^2 (and per m^2): a pull toward the warm start, so what no marker sees holds still
FIRST_ITERATIONS = 100  # LM iterations at most for the first frame, from the start pose
HEAD_ITERATIONS = 24  # ... for the first frame of each run, from the first frame of the run before
ITERATIONS = 8  # ... for every other frame, from the frame before
TOLERANCE = 1e-4  # a frame is done when a step lowers its cost by less than this fraction
STEP = 1e-7  # ... or when its step is smaller than this (radians, metres)
REPAIR, FLOOR = 1.5, 5e-4  # a frame fitting worse than REPAIR x the median frame RMS plus FLOOR (m) is solved again
RUN = 1.0  # runs of about RUN sqrt(F) frames
SWEEPS = 4  # smoothing passes over the whole take
BLOCK = 256  # frames per LM batch in the smoothing passes: bounds the Jacobians' memory


@dataclass(frozen=True, eq=False)
class Markers:
    """Points rigid to segments: marker k rides on segment `segments[k]` at `offsets[k]`, metres in that
    segment's frame (origin at its proximal joint, +z along it), and counts `weights[k]` in the fit."""

    segments: np.ndarray  # (M,) segment indices into Body.segments
    offsets: np.ndarray  # (M, 3) metres
    weights: np.ndarray  # (M,) relative weights, >= 0
    names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        segments = np.asarray(self.segments, dtype=np.int64).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(len(segments), 3)
        weights = np.broadcast_to(np.asarray(self.weights, dtype=np.float64), segments.shape).copy()
        if (weights < 0).any() or not np.isfinite(weights).all() or not np.isfinite(offsets).all():
            raise ValueError("marker weights must be finite and >= 0, offsets finite")
        if self.names and len(self.names) != len(segments):
            raise ValueError(f"{len(self.names)} names for {len(segments)} markers")
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "weights", weights)

    def __len__(self) -> int:
        return len(self.segments)


@dataclass(frozen=True, eq=False)
class MarkerFit:
    """A solved take and its residual report (OpenSim's IK reports the same: per marker, RMS and max)."""

    angles: np.ndarray  # (F, S, 3) radians, segments in body order: an angles take as `solve` gives
    root_at: np.ndarray  # (F, 3) metres: the root translation
    residuals: np.ndarray  # (F, M) metres from each seen marker to its fitted place, NaN where unseen
    marker_rms: np.ndarray  # (M,) over the frames that saw the marker (NaN if none did)
    marker_max: np.ndarray  # (M,)
    frame_rms: np.ndarray  # (F,) over the markers seen in the frame (NaN if none was)
    frame_max: np.ndarray  # (F,)
    rms: float  # over every seen sample
    max: float


@dataclass(frozen=True, eq=False)
class _Problem:
    model: Model
    coupling: Coupling
    markers: Markers
    observed: np.ndarray  # (F, M, 3), 0 where unseen
    seen: np.ndarray  # (F, M)
    weight: np.ndarray  # (F, M) sqrt(weight), 0 where unseen


def fit_markers(body: Body, markers: Markers, observed: np.ndarray, *, limits: Limits | None = None,
                initial: tuple[np.ndarray, np.ndarray] | None = None, smoothing: float = 0.0) -> MarkerFit:
    """Fit `body` to `observed` (F, M, 3) skeleton-space marker positions, NaN where unseen.

    `limits` replaces the body's (as Segment.limits, per segment and axis; None unbounded) and bounds the
    fit; the body's locks hold. `initial` is the pose (S, 3 angles, 3 root translation) the first frame
    starts from; by default the rest pose set on the markers rigid to the root. `smoothing` (m^2 per
    rad^2) weighs each frame's distance from the mean of its neighbours: 0 fits every frame alone."""
    obs = np.asarray(observed, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[1:] != (len(markers), 3):
        raise ValueError(f"observed must be (frames, {len(markers)}, 3), not {obs.shape}")
    if len(markers) and (markers.segments.min() < 0 or markers.segments.max() >= len(body.segments)):
        raise ValueError(f"a marker's segment is not one of the {len(body.segments)} of `{body.name}`")
    if not smoothing >= 0 or not math.isfinite(smoothing):
        raise ValueError("smoothing must be finite and >= 0")
    m = model(body, limits)
    seen = np.isfinite(obs).all(axis=-1)
    problem = _Problem(m, coupling(m, markers.segments), markers, np.where(seen[..., None], obs, 0.0), seen,
                       np.sqrt(markers.weights)[None] * seen)
    count = len(obs)
    if count == 0:
        empty = np.zeros((0, len(markers)))
        return MarkerFit(np.zeros((0, len(body.segments), 3)), np.zeros((0, 3)), empty, np.full(len(markers), np.nan),
                         np.full(len(markers), np.nan), np.zeros(0), np.zeros(0), math.nan, math.nan)
    if initial is None:
        start = _start(problem, body)
    else:
        angles, root_at = (np.asarray(a, dtype=np.float64) for a in initial)
        start = project(m, pack(m, angles.reshape(1, -1, 3), root_at.reshape(1, 3)))
    q = _sequence(problem, start)
    if smoothing > 0:
        q = _smooth(problem, q, smoothing)
    return _report(problem, q)


def _sequence(problem: _Problem, start: np.ndarray) -> np.ndarray:
    """Every frame warm-started from the one before. The take is cut into runs of about sqrt(F) frames:
    the first frame of each run is solved from the first of the run before, one after another, and then
    step k solves frame k of every run at once, so a take costs about 2 sqrt(F) batched solves."""
    count = len(problem.observed)
    run = max(1, int(RUN * math.sqrt(count)))
    heads = np.arange(0, count, run)
    q = np.empty((count, problem.model.size))
    prev = start
    for n, h in enumerate(heads):
        prev = q[h:h + 1] = _descend(problem, np.array([h]), prev, prev, HOLD,
                                     FIRST_ITERATIONS if n == 0 else HEAD_ITERATIONS)
    for k in range(1, run):
        idx = heads + k
        idx = idx[idx < count]
        if not len(idx):
            continue
        guess = q[idx - 1]
        if k > 1:  # the frame before moved on at its pace: start where that carries it
            guess = project(problem.model, 2 * guess - q[idx - 2])
        q[idx] = _descend(problem, idx, guess, q[idx - 1], HOLD, ITERATIONS)
    return _repair(problem, q)


def _repair(problem: _Problem, q: np.ndarray) -> np.ndarray:
    """Runs of frames that fit much worse than the take's median, solved again backwards from the
    frame after each run, every run side by side; a frame keeps whichever fit is closer.

    Tracking forward from a singular pose (an elbow straight at its limit, whose twist nothing then
    shows) can leave a chain in a wrong basin until it is next singular; the frames after the run, in
    the right basin, lead the backward pass into it."""
    count = len(q)
    misfit = _misfit(problem, np.arange(count), q)
    seen = problem.seen.sum(axis=1)
    rms = np.sqrt(misfit / np.maximum(seen, 1))
    bad = (rms > REPAIR * float(np.median(rms[seen > 0])) + FLOOR) if (seen > 0).any() else np.zeros(count, bool)
    edges = np.flatnonzero(np.diff(np.r_[0, bad.astype(np.int8), 0]))
    starts, ends = edges[::2], edges[1::2]  # runs [start, end)
    keep = ends < count  # a run that reaches the last frame has no frame after it to start from
    starts, ends = starts[keep], ends[keep]
    for k in range(1, int((ends - starts).max(initial=0)) + 1):
        idx = (ends - k)[ends - k >= starts]
        if not len(idx):
            break
        trial = _descend(problem, idx, q[idx + 1], q[idx + 1], HOLD, HEAD_ITERATIONS)
        better = _misfit(problem, idx, trial) < misfit[idx]
        q[idx[better]] = trial[better]
        misfit[idx[better]] = _misfit(problem, idx[better], trial[better])
    return q


def _misfit(problem: _Problem, idx: np.ndarray, q: np.ndarray) -> np.ndarray:
    """(B,) the weighted squared distance of the seen markers from where `q` puts them."""
    mk = problem.markers
    rot, origin, _ = frames(problem.model, q)
    r = problem.weight[idx][..., None] * (positions(rot, origin, mk.segments, mk.offsets) - problem.observed[idx])
    return (r * r).sum(axis=(1, 2))


def _smooth(problem: _Problem, q: np.ndarray, weight: float) -> np.ndarray:
    """Sweeps of the coupled problem, each frame pulled toward the mean of its neighbours as they were
    after the sweep before (a Jacobi iteration: zero phase, and every frame of a block moves at once)."""
    count = len(q)
    if count < 2:
        return q
    for _ in range(SWEEPS):
        near = np.empty_like(q)
        near[1:-1] = (q[:-2] + q[2:]) / 2
        near[0], near[-1] = q[1], q[-2]
        anchor = (HOLD * q + weight * near) / (HOLD + weight)
        out = np.empty_like(q)
        for begin in range(0, count, BLOCK):
            idx = np.arange(begin, min(begin + BLOCK, count))
            out[idx] = _descend(problem, idx, q[idx], anchor[idx], HOLD + weight, ITERATIONS)
        q = out
    return q


def _descend(problem: _Problem, idx: np.ndarray, q: np.ndarray, anchor: np.ndarray, pull: float,
             iterations: int) -> np.ndarray:
    """Levenberg-Marquardt on frames `idx` from `q` (B, N), each trial step projected onto the limits.

    The cost is the weighted squared distance of every seen marker from its place plus `pull` times the
    squared distance of the parameters from `anchor`. The damping is Marquardt's (the normal matrix's
    diagonal, floored), per frame: a frame whose step fails to lower its cost keeps its pose and
    damps harder, and a frame is done when its cost stops falling or its step vanishes. Each
    iteration works on the frames not yet done only."""
    m = problem.model
    q = project(m, q.copy())
    cost, normal, grad = _linearise(problem, idx, q, anchor, pull)
    damping = np.full(len(q), 1e-3)
    live = np.arange(len(q))  # rows of q still being solved; cost, normal, grad and damping are theirs
    eye = np.eye(m.size, dtype=bool)
    for _ in range(iterations):
        here = q[live]
        scale = np.maximum(np.diagonal(normal, axis1=1, axis2=2), 1e-9)
        system = normal.copy()
        system[:, eye] += damping[:, None] * scale
        rhs = -grad
        frozen = _frozen(m, here, grad)
        if frozen.any():  # an active bound or lock: its parameter stays, the others step without it
            system = np.where(frozen[:, :, None] | frozen[:, None, :], 0.0, system)
            system[:, eye] = np.where(frozen, 1.0, system[:, eye])
            rhs = np.where(frozen, 0.0, rhs)
        step = np.linalg.solve(system, rhs[..., None])[..., 0]
        trial = project(m, here + step)
        t_cost, t_normal, t_grad = _linearise(problem, idx[live], trial, anchor[live], pull)
        better = t_cost < cost
        q[live] = np.where(better[:, None], trial, here)
        normal = np.where(better[:, None, None], t_normal, normal)
        grad = np.where(better[:, None], t_grad, grad)
        # done where the trial barely changes the cost, better or worse (at the optimum rounding decides)
        done = (np.abs(cost - t_cost) <= TOLERANCE * cost) | (np.abs(step).max(axis=1) < STEP) | (damping > 1e10)
        cost = np.where(better, t_cost, cost)
        damping = np.where(better, np.maximum(damping / 3, 1e-9), damping * 4)
        if done.all():
            break
        if done.any():
            keep = ~done
            live, cost, normal, grad, damping = live[keep], cost[keep], normal[keep], grad[keep], damping[keep]
    return q


def _frozen(m: Model, q: np.ndarray, grad: np.ndarray) -> np.ndarray:
    """(B, N) parameters a step must leave alone: at a bound that the descent pushes against (a step
    clipped there would spoil the others' share of it), or held at 0 by a lock whose condition fails."""
    angle = q[:, 3:]
    edge = 1e-12
    out = np.zeros(q.shape, dtype=bool)
    out[:, 3:] = ((angle <= m.lo + edge) & (grad[:, 3:] > 0)) | ((angle >= m.hi - edge) & (grad[:, 3:] < 0))
    for a, c, threshold in m.locks:
        out[:, 3 + a] |= ~(q[:, 3 + c] > threshold)
    return out


def _linearise(problem: _Problem, idx: np.ndarray, q: np.ndarray, anchor: np.ndarray,
               pull: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cost (B,), Gauss-Newton normal matrix (B, N, N) and gradient (B, N) at `q`."""
    m, mk = problem.model, problem.markers
    rot, origin, angles = frames(m, q)
    points = positions(rot, origin, mk.segments, mk.offsets)
    w = problem.weight[idx]
    r = w[..., None] * (points - problem.observed[idx])  # (B, M, 3)
    jac = jacobian(m, problem.coupling, rot, origin, angles, points, w)
    normal, grad = normal_equations(m, problem.coupling, jac, r)
    off = q - anchor
    normal[:, np.eye(m.size, dtype=bool)] += pull
    grad += pull * off
    cost = (r * r).sum(axis=(1, 2)) + pull * (off * off).sum(axis=1)
    return cost, normal, grad


def _start(problem: _Problem, body: Body) -> np.ndarray:
    """The first frame's start: the rest pose, its root set by the rotation and translation that best
    carry the markers rigid to the root onto where the first frame saw them (Kabsch), or all the seen
    markers where fewer than three rigid ones are seen."""
    m, mk = problem.model, problem.markers
    rest = np.array([s.rest for s in body.segments], dtype=np.float64)[None]
    root_axes = m.seg == 0
    rest[0, 0] = 0.0  # the root's rotation is what the fit finds
    q = project(m, pack(m, rest, np.zeros((1, 3))))
    rot, origin, _ = frames(m, q)
    local = positions(rot, origin, mk.segments, mk.offsets)[0]  # (M, 3) in the root's frame
    seen = problem.weight[0] > 0
    moving = np.zeros(len(mk), dtype=bool)
    pairs = problem.coupling
    turning = pairs.param >= 3
    turning[turning] = ~root_axes[pairs.param[turning] - 3]
    moving[pairs.marker[turning]] = True  # markers that a joint below the root turns
    use = seen & ~moving if np.count_nonzero(seen & ~moving) >= 3 else seen
    if np.count_nonzero(use) < 3:
        return project(m, pack(m, np.array([s.rest for s in body.segments])[None], np.array([body.root_at])))
    a, b = local[use], problem.observed[0, use]
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((b - cb).T @ (a - ca))
    turn = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    root = matrix_euler(turn)
    rest[0, 0] = root
    q = pack(m, rest, (cb - turn @ ca)[None])
    return project(m, q)


def _report(problem: _Problem, q: np.ndarray) -> MarkerFit:
    """The fitted pose and OpenSim's report: each seen marker's distance from where the pose puts it."""
    m, mk = problem.model, problem.markers
    rot, origin, angles = frames(m, q)
    seen = problem.seen
    points = positions(rot, origin, mk.segments, mk.offsets)
    dist = np.where(seen, np.linalg.norm(points - problem.observed, axis=-1), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.where(seen, dist * dist, 0.0)
        n_marker, n_frame = seen.sum(axis=0), seen.sum(axis=1)
        marker_rms = np.where(n_marker > 0, np.sqrt(sq.sum(axis=0) / np.maximum(n_marker, 1)), np.nan)
        frame_rms = np.where(n_frame > 0, np.sqrt(sq.sum(axis=1) / np.maximum(n_frame, 1)), np.nan)
        marker_max = np.where(n_marker > 0, np.where(seen, dist, -1.0).max(axis=0, initial=-1.0), np.nan)
        frame_max = np.where(n_frame > 0, np.where(seen, dist, -1.0).max(axis=1, initial=-1.0), np.nan)
    total = int(seen.sum())
    rms = math.sqrt(float(sq.sum()) / total) if total else math.nan
    worst = float(np.nanmax(dist)) if total else math.nan
    _, root_at = unpack(m, q)
    return MarkerFit(angles, np.ascontiguousarray(root_at), dist, marker_rms, marker_max, frame_rms, frame_max,
                     rms, worst)
