"""Row (14c): the whole-body marker solver's frames a second, against a per-frame scipy loop.

Input: std.human walking (the language's walk, 12 steps at 120 Hz, compiled from source), 40 skin
markers (two on each segment but the root and the neck, a radius out from the bone), 1 mm Gaussian
noise and 5% of the samples dropped. Subject: `runtime.solve.whole_body.fit_markers` on every frame.
Baseline: the usual way to write it, `scipy.optimize.least_squares` frame by frame (trust-region
reflective within the same bounds, Jacobians by 2-point differences), on the same residuals of the
same parameters, each frame warm-started from the one before; it runs on a slice and is compared per
frame. It does not know the knee lock (a straight knee's turn is free to it), which only makes it
cheaper.

Targets (issue 14): at least 1,000 frames a second, and 10 times the loop's rate. Checked: both put
the joints within millimetres of the truth (asserted: 5 mm RMS for the solver, 10 mm for the
loop), and the row reports how far apart they are.
"""

from __future__ import annotations

import math

import numpy as np

from bench.timing import Row, Timing, fmt_s, measure, samples_text, work_dir
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.runtime.solve import body_model
from marionette_lang.runtime.solve.whole_body import Markers, fit_markers

FPS_TARGET = 1_000.0
RATIO_TARGET = 10.0
SLICE = 40  # frames the scipy loop runs on
ROUNDS = 3
SUBJECT_PER_ROUND = 3
SOURCE = """marionette 1
use std.human
scene walking {
  fps 120
  figure wendy : female_50 { walk { step 70cm speed 1.3m/s steps 12 timing even } }
}
"""


def walk() -> tuple[Body, np.ndarray, np.ndarray]:
    path = work_dir("whole_body") / "walk.mar"
    path.write_text(SOURCE, encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, "\n".join(diags.render(d) for d in diags.items)
    scene = program.scene("walking")
    fig = scene.figures[0]
    angles, root_at = sample_figure(fig, np.arange(scene.start, scene.start + scene.frame_count, dtype=np.float64))
    return fig.body, angles, root_at


def markers(body: Body) -> Markers:
    segs, offsets = [], []
    for s, seg in enumerate(body.segments):
        if seg.parent < 0 or seg.name == "neck":
            continue
        for k in range(2):
            turn = math.pi * k + 0.4 * s + 0.5
            segs.append(s)
            offsets.append((seg.radius * math.cos(turn), seg.radius * math.sin(turn), (0.3 + 0.4 * k) * seg.length))
    return Markers(np.array(segs), np.array(offsets), np.ones(len(segs)))


def joints(body: Body, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    skel = skeleton(body)
    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))[..., :3, 3]


def scipy_loop(body: Body, mk: Markers, observed: np.ndarray, start: np.ndarray) -> np.ndarray:
    """(F, N) parameters, frame by frame with scipy's least_squares and numeric Jacobians."""
    from scipy.optimize import least_squares

    m = body_model.model(body)
    lo, hi = np.r_[-np.inf, -np.inf, -np.inf, m.lo], np.r_[np.inf, np.inf, np.inf, m.hi]
    out = np.empty((len(observed), m.size))
    x = start
    for f, obs in enumerate(observed):
        seen = np.isfinite(obs).all(axis=1)
        w = np.sqrt(mk.weights[seen])[:, None]

        def residual(q: np.ndarray, seen: np.ndarray = seen, w: np.ndarray = w, obs: np.ndarray = obs) -> np.ndarray:
            rot, origin, _ = body_model.frames(m, q[None])
            return (w * (body_model.positions(rot, origin, mk.segments[seen], mk.offsets[seen])[0] - obs[seen])).ravel()

        x = least_squares(residual, np.clip(x, lo, hi), jac="2-point", bounds=(lo, hi), method="trf").x
        out[f] = x
    return out


def run() -> Row:
    body, angles, root_at = walk()
    mk = markers(body)
    truth = joints(body, angles, root_at)
    skel = skeleton(body)
    joint = np.array([int(np.flatnonzero(skel.segment_of == s)[0]) for s in mk.segments])
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))[:, joint]
    rng = np.random.default_rng(14)
    observed = np.einsum("fmij,mj->fmi", world[..., :3, :3], mk.offsets) + world[..., :3, 3]
    observed += rng.normal(0.0, 1e-3, observed.shape)
    observed[rng.random(observed.shape[:2]) < 0.05] = np.nan
    frames = len(observed)

    fit = fit_markers(body, mk, observed)  # also the warm-up
    error = float(np.sqrt(((joints(body, fit.angles, fit.root_at) - truth) ** 2).sum(-1).mean()))
    assert error <= 5e-3, error
    m = body_model.model(body)
    start = body_model.pack(m, fit.angles[:1], fit.root_at[:1])[0]
    part = observed[:SLICE]
    loop = scipy_loop(body, mk, part, start)
    loop_angles, loop_root = body_model.unpack(m, loop)
    loop_error = float(np.sqrt(((joints(body, loop_angles, loop_root) - truth[:SLICE]) ** 2).sum(-1).mean()))
    assert loop_error <= 10e-3, loop_error
    slice_error = float(np.sqrt(((joints(body, fit.angles[:SLICE], fit.root_at[:SLICE]) - truth[:SLICE]) ** 2)
                                .sum(-1).mean()))
    apart = float(np.sqrt(((joints(body, loop_angles, loop_root) - joints(body, fit.angles[:SLICE],
                                                                          fit.root_at[:SLICE])) ** 2).sum(-1).mean()))
    subject: list[float] = []
    baseline: list[float] = []
    for _ in range(ROUNDS):
        # three runs of the solver a round (it takes under a second, the loop about two minutes): a neighbour's
        # burst on this shared machine moved a three-sample median by 15%
        subject += measure(lambda: fit_markers(body, mk, observed), SUBJECT_PER_ROUND).samples
        baseline += [s * frames / SLICE for s in measure(lambda: scipy_loop(body, mk, part, start), 1).samples]
    st, bt = Timing(tuple(subject)), Timing(tuple(baseline))
    rate = frames / st.median
    ratio = bt.median / st.median
    details = [
        f"{frames:,} frames of std.human walking at 120 Hz, {len(mk)} skin markers, 1 mm noise, 5% dropout.",
        f"Whole-body solver: joint position RMS {1000 * error:.2f} mm against the truth (asserted <= 5 mm), "
        f"marker residual RMS {1000 * fit.rms:.2f} mm.",
        f"scipy loop on the first {SLICE} frames: joint position RMS {1000 * loop_error:.2f} mm against the truth "
        f"(asserted <= 10 mm; the solver's there: {1000 * slice_error:.2f} mm), {1000 * apart:.2f} mm from the "
        "solver's.",
        f"Solver: median {fmt_s(st.median)} of {len(subject)} runs ({samples_text(st)}), {rate:,.0f} frames/s "
        f"(target >= {FPS_TARGET:,.0f}).",
        f"scipy loop: timed on {SLICE} frames and scaled to {frames:,}: median {fmt_s(bt.median)} "
        f"({samples_text(bt)}), {frames / bt.median:,.1f} frames/s. The ratio compares per-frame medians.",
    ]
    return Row("14c", f"whole-body marker solver, {len(mk)} markers on std.human",
               f"whole_body.fit_markers ({rate:,.0f} frames/s)", f"per-frame scipy least_squares, {SLICE} frames",
               st, bt, "loop / solver", ratio, f">= {RATIO_TARGET:g}x and >= {FPS_TARGET:,.0f} frames/s",
               ratio >= RATIO_TARGET and rate >= FPS_TARGET, details)
