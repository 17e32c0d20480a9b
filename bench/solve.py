"""Row (4b): solving joint positions to joint angles, vectorised against a naive per-frame loop.

Input: std.human's 22 distal-joint positions over 100,000 frames of a smooth motion inside the
limits (every joint swinging at its own rate, the root travelling and turning), made by the
runtime's forward kinematics. The subject is `runtime.solve.solve` on all of them. The baseline
is the thesis's program, frame by frame and joint by joint: the parent's 4x4 world transform
inverted with numpy, the point brought into it, angles by `math.atan2` on scalars, the same
choices as the solver (solve.plan's steps, the branch rule; no look-ahead, which changes angles
but never positions). It is slow, so it runs on the first 2,000 frames and is compared per frame.

Checked: the solver reproduces every input point within 1e-6 m, and the loop's angles put every
joint within 1e-9 m of where the solver's do (forward kinematics of both).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from bench.timing import Row, Timing, fmt_s, measure, samples_text, work_dir
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import Skeleton, skeleton
from marionette_lang.runtime.solve import solve, steps_for
from marionette_lang.runtime.solve.plan import FIXED, HINGE, ORIENTED, REST, Step

FRAMES = 100_000
SLICE = 2_000  # frames the naive loop runs on
TARGET = 50.0
ROUNDS = 3
Vec = tuple[float, float, float]


def body() -> Body:
    path = work_dir("solve") / "human.mar"
    path.write_text("marionette 1\nuse std.human\n", encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, "\n".join(diags.render(d) for d in diags.items)
    return next(b for b in program.bodies if b.name == "human")


def motion(b: Body, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(F, S, 3) angles inside the limits (knees bent, so their x is free) and (F, 3) root path."""
    rng = np.random.default_rng(4)
    t = np.arange(frames) / 30.0
    angles = np.empty((frames, len(b.segments), 3))
    for i, seg in enumerate(b.segments):
        for axis, lim in enumerate(seg.limits):
            lo, hi = (-math.pi, math.pi) if lim is None else lim
            if seg.lock is not None and axis == seg.lock.cond_axis:
                lo = max(lo, seg.lock.threshold + 1e-3)
            angles[:, i, axis] = (lo + hi) / 2 + (hi - lo) / 2 * np.sin(rng.uniform(0.2, 2.0) * t + rng.uniform(0, 6.3))
    root_at = np.stack([np.sin(0.05 * t), np.cos(0.07 * t), 0.94 + 0.03 * np.sin(2 * t)], axis=1)
    return angles, root_at


def joints(skel: Skeleton, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    """(F, J, 3) every joint's position, end joints included."""
    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))[..., :3, 3]


def distal(skel: Skeleton, positions: np.ndarray) -> np.ndarray:
    """(F, S, 3): each segment's distal joint is the origin of any joint whose parent it is."""
    child = {int(skel.segment_of[skel.parents[j]]): j for j in range(1, skel.size)}
    return positions[:, [child[s] for s in range(len(child))]]


# --- the naive loop -------------------------------------------------------------------------------

def _rot(a: Vec) -> np.ndarray:
    """4x4 Rz(z) Ry(y) Rx(x), clockwise angles (SPEC section 5), from scalars."""
    cx, cy, cz = math.cos(a[0]), math.cos(a[1]), math.cos(a[2])
    sx, sy, sz = -math.sin(a[0]), -math.sin(a[1]), -math.sin(a[2])
    return np.array([[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx, 0.0],
                     [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx, 0.0],
                     [-sy, cy * sx, cy * cx, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class _Plain:
    """A step's limits and rest as Python floats: numpy scalars would make the loop slower still."""

    lo: tuple[float, ...]
    hi: tuple[float, ...]
    rest: tuple[float, ...]
    lock: tuple[int, int, float] | None


@lru_cache(maxsize=256)
def _plain(st: Step) -> _Plain:
    return _Plain(tuple(map(float, st.lo)), tuple(map(float, st.hi)), tuple(map(float, st.rest)), st.lock)


def _inside(st: Step, a: Vec, axes: tuple[int, ...]) -> bool:
    p = _plain(st)
    for i in axes:
        if math.isfinite(p.lo[i]) and (a[i] - p.lo[i]) % math.tau > p.hi[i] - p.lo[i] + 1e-9:
            return False
    if p.lock is not None:
        axis, cond, threshold = p.lock
        bounded = math.isfinite(p.lo[cond])
        value = p.lo[cond] + (a[cond] - p.lo[cond]) % math.tau if bounded else _wrap(a[cond])
        if value <= threshold and abs(_wrap(a[axis])) > 1e-9:
            return False
    return True


def _pick(st: Step, a1: Vec, a2: Vec, axes: tuple[int, ...] = (0, 1, 2)) -> Vec:
    in1, in2 = _inside(st, a1, axes), _inside(st, a2, axes)
    if in1 != in2:
        return a2 if in2 else a1
    rest = _plain(st).rest
    near = sum(abs(_wrap(a2[i] - rest[i])) - abs(_wrap(a1[i] - rest[i])) for i in axes)
    return a2 if near < 0 else a1


def _wrap(a: float) -> float:
    return (a + math.pi) % math.tau - math.pi


def _held(st: Step, q: np.ndarray, axis: int, v: float) -> Vec:
    n = math.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2)
    dx, dy, dz = q[0] / n, q[1] / n, q[2] / n
    if axis == 2:
        mx, my, _ = _rot((0.0, 0.0, v))[:3, :3].T @ (dx, dy, dz)
        h = math.hypot(mx, dz)
        x = math.atan2(my, h)
        y = math.atan2(-mx, dz) if h > 1e-12 else _plain(st).rest[1]
        return _pick(st, (x, y, v), (math.pi - x, y + math.pi, v), (0, 1))
    cv, sv = math.cos(v), math.sin(v)
    f = math.atan2(math.sqrt(max(dx * dx + dy * dy - sv * sv, 0.0)) / abs(cv), dz / cv)
    out = []
    for g in (f, -f):
        qx, qy = (-math.sin(g) * cv, sv) if axis == 0 else (-sv * math.cos(g), math.sin(g))
        dot, crs = qx * dx + qy * dy, qy * dx - qx * dy
        z = math.atan2(crs, dot) if math.hypot(dot, crs) > 1e-24 else _plain(st).rest[2]
        out.append((v, g, z) if axis == 0 else (g, v, z))
    return _pick(st, out[0], out[1], (1, 2) if axis == 0 else (0, 2))


def _hinge(st: Step, q: np.ndarray) -> Vec:
    assert st.held in (0, 1), "std.human's hinges turn about x; the loop knows x and y"
    p = _plain(st)
    a = [p.lo[i] if p.lo[i] == p.hi[i] else p.rest[i] for i in range(3)]
    m = np.linalg.inv(_rot((0.0, a[1] if st.held == 0 else 0.0, a[2])))[:3, :3] @ q  # x and y only here
    a[st.held] = math.atan2(m[1], m[2]) if st.held == 0 else math.atan2(-m[0] * math.copysign(1, math.cos(a[0])),
                                                                        m[2] * math.copysign(1, math.cos(a[0])))
    return a[0], a[1], a[2]


def _euler(m: np.ndarray, st: Step) -> Vec:
    b = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    a, c = math.atan2(m[1, 0], m[0, 0]), math.atan2(m[2, 1], m[2, 2])
    first = (-c, -b, -a)
    return _pick(st, first, (first[0] + math.pi, math.pi - first[1], first[2] + math.pi))


def _twisted(st: Step, q: np.ndarray, inv: np.ndarray, pts: np.ndarray) -> Vec:
    aim = _held(st, q, 2, 0.0)
    base = _rot(aim)
    cs = [0.0, 0.0]
    for k, u in zip(st.rigid, st.vectors if st.vectors is not None else [], strict=True):
        b = base[:3, :3].T @ (inv @ np.append(pts[k], 1.0))[:3]
        cs[0] += b[0] * u[0] + b[1] * u[1]
        cs[1] += b[1] * u[0] - b[0] * u[1]
    d = q / np.linalg.norm(q)
    for h in st.hinges:
        b = base[:3, :3].T @ ((inv @ np.append(pts[h.child], 1.0))[:3] - st.length * d)
        p, r = b[0] * h.normal[0] + b[1] * h.normal[1], b[1] * h.normal[0] - b[0] * h.normal[1]
        psi, delta = math.atan2(r, p), math.acos(max(-1.0, min(1.0, h.offset * np.linalg.norm(b) / math.hypot(p, r))))
        best = None
        for phi in (psi + delta, psi - delta):
            u = (_rot((0.0, 0.0, -phi))[:3, :3].T @ b)  # Rz'(phi)^T b with Rz' standard, i.e. Rz(-phi)
            a = _hinge(h.step, u)
            if best is None or _pick(h.step, best[1], a, (h.step.held,)) is a:
                best = (phi, a)
        assert best is not None
        cs[0] += h.weight * math.cos(best[0])
        cs[1] += h.weight * math.sin(best[0])
    phi = math.atan2(cs[1], cs[0])
    return _euler(base[:3, :3] @ _rot((0.0, 0.0, -phi))[:3, :3], st)


def _fitted(st: Step, inv: np.ndarray, pts: np.ndarray) -> Vec:
    assert st.vectors is not None
    cov = sum(np.outer((inv @ np.append(pts[k], 1.0))[:3], u) for k, u in zip(st.rigid, st.vectors, strict=True))
    u, _, vt = np.linalg.svd(cov)
    m = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return _euler(m, st)


def naive_solve(b: Body, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame by frame, segment by segment (fully observed input)."""
    steps = steps_for(b)
    frames = len(points)
    angles = np.empty((frames, len(steps), 3))
    for f in range(frames):
        pts = points[f]
        world: list[np.ndarray] = []
        for st in steps:
            if st.parent < 0:
                parent = np.eye(4)
                parent[:3, 3] = pts[0]
            else:
                parent = world[st.parent] @ np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, st.offset], [0, 0, 0, 1.0]])
            inv = np.linalg.inv(parent)
            q = (inv @ np.append(pts[st.segment], 1.0))[:3]
            if st.kind in (FIXED, REST):
                a = tuple(st.lo if st.kind == FIXED else st.rest)
            elif st.kind == HINGE:
                a = _hinge(st, q)
            elif st.kind == ORIENTED:
                a = _fitted(st, inv, pts) if st.length == 0 else _twisted(st, q, inv, pts)
            else:
                a = _held(st, q, st.held, st.value)
            angles[f, st.segment] = a
            world.append(parent @ _rot(a))
    return angles, points[:, 0].copy()


def run() -> Row:
    b = body()
    skel = skeleton(b)
    truth_angles, truth_root = motion(b, FRAMES)
    truth = joints(skel, truth_angles, truth_root)
    points = distal(skel, truth)
    sol = solve(b, points)  # also the warm-up
    error = float(np.abs(joints(skel, sol.angles, sol.root_at) - truth).max())
    assert error <= 1e-6, error
    part = points[:SLICE]
    slow_angles, slow_root = naive_solve(b, part)
    fast_joints = joints(skel, sol.angles[:SLICE], sol.root_at[:SLICE])
    agree = float(np.abs(joints(skel, slow_angles, slow_root) - fast_joints).max())
    assert agree <= 1e-9, agree
    same = float(np.mean(np.abs((slow_angles - sol.angles[:SLICE] + math.pi) % math.tau - math.pi) < 1e-9))
    vec: list[float] = []
    naive: list[float] = []
    for _ in range(ROUNDS):
        vec += measure(lambda: solve(b, points), 1).samples
        naive += [s * FRAMES / SLICE for s in measure(lambda: naive_solve(b, part), 1).samples]
    vt, nt = Timing(tuple(vec)), Timing(tuple(naive))
    speedup = nt.median / vt.median
    details = [
        f"{FRAMES:,} frames x {len(b.segments)} segments of std.human, a smooth motion inside the limits.",
        f"Round trip: solved angles put every joint (end joints included) within {error:.1e} m of the input "
        "(asserted <= 1e-6).",
        f"Naive loop on the first {SLICE:,} frames: its joints within {agree:.1e} m of the solver's (asserted "
        f"<= 1e-9); {same:.1%} of its angles equal the solver's (the rest differ by a branch, same positions).",
        f"Vectorised: median {fmt_s(vt.median)} of {len(vec)} runs ({samples_text(vt)}), "
        f"{vt.median / FRAMES * 1e6:.1f} us per frame.",
        f"Naive: timed on {SLICE:,} frames and scaled by {FRAMES // SLICE} to {FRAMES:,}: median {fmt_s(nt.median)} "
        f"({samples_text(nt)}), {nt.median / FRAMES * 1e6:.0f} us per frame. The ratio compares per-frame medians.",
    ]
    return Row("4b", f"solving positions to angles, {FRAMES:,} frames x {len(b.segments)} segments",
               "solve.solve (vectorised)", f"per-frame loop (4x4 inverse, scalar atan2), {SLICE:,} frames",
               vt, nt, "loop / vectorised", speedup, f">= {TARGET:g}x", speedup >= TARGET, details)
