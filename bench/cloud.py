"""Row (3a): sampling a 100,000-point cloud person against drawing its random numbers.

Subject: `runtime.cloud.sample` for std.human's female_50 body (the segments' lengths and
radii as the compiler resolves them), 100,000 points, seed 7: allocation over the segments by
ellipsoid volume, four uniform draws per point, positions, normals and colours. Baseline: the
floor of any sampler that draws four uniform numbers per point, `numpy.random.default_rng(7)
.random((4, 100000))` and nothing else. The issue gives no target for this row; the ratio is
reported. Checked: the sampler's positions along the axes are exactly those draws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bench.timing import Row, Timing, fmt_s, measure, samples_text, work_dir
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure
from marionette_lang.runtime.cloud import ellipsoids, sample
from marionette_lang.runtime.evaluate import figure_cloud
from marionette_lang.runtime.skeleton import skeleton

POINTS = 100_000
SEED = 7
ROUNDS = 7
PER_ROUND = 5
THESIS = ("For scale, the thesis drew stick figures at 2 frames per second and the cloud person at one "
          "to two minutes a frame.")
SOURCE = f"""use std.human
scene cloud {{
  frames 0..0
  style cloud {{ points {POINTS} seed {SEED} }}
  figure ada : female_50 {{ }}
}}
"""


@dataclass
class ReportedRow(Row):
    """A row with no target: the ratio is reported, not judged."""

    @property
    def verdict(self) -> str:
        return "reported"


def figure() -> Figure:
    path = work_dir("cloud") / "cloud.mar"
    path.write_text(SOURCE, encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, "\n".join(diags.render(d) for d in diags.items)
    return program.scene("cloud").figures[0]


def run() -> Row:
    fig = figure()
    style = fig.styles.cloud
    segs = fig.body.segments
    lengths = np.array([s.length for s in segs])
    radii = np.array([s.radius for s in segs])
    skip = np.array([s.parent < 0 for s in segs])
    bone, flesh = np.array(style.bone), np.array(style.flesh)

    def subject() -> object:
        return sample(lengths, radii, POINTS, SEED, style.bones, bone, flesh, skip)

    def floor() -> object:
        return np.random.default_rng(SEED).random((4, POINTS))

    cloud, draws = subject(), floor()
    assert len(cloud.local) == POINTS
    centre, half, _ = ellipsoids(lengths, radii)
    u = ((cloud.local[:, 2] - centre[cloud.segment]) / half[cloud.segment] + 1.0) / 2.0
    error = float(np.abs(u - draws[0]).max())
    assert error < 1e-12, error
    again = subject()
    assert np.array_equal(again.local, cloud.local) and np.array_equal(again.colors, cloud.colors)
    sub: list[float] = []
    base: list[float] = []
    for _ in range(ROUNDS):
        sub += measure(subject, PER_ROUND, warmup=1).samples
        base += measure(floor, PER_ROUND, warmup=1).samples
    st, bt = Timing(tuple(sub)), Timing(tuple(base))
    whole = measure(lambda: figure_cloud(fig, skeleton(fig.body)), PER_ROUND, warmup=1)
    ratio = st.median / bt.median
    details = [
        THESIS + f" Sampling this cloud takes {fmt_s(st.median)}.",
        f"Body: std.human female_50, {len(segs)} segments ({int(skip.sum())} without points); {POINTS:,} points, "
        f"seed {SEED}, bones {style.bones:.0%}.",
        f"Checked: the sampler's positions along the axes are the floor's first draws (largest difference "
        f"{error:.1e}); the same seed gives the same cloud.",
        f"Sampler: median {fmt_s(st.median)} of {len(sub)} runs ({samples_text(st)}), "
        f"{st.median / POINTS * 1e9:.0f} ns a point.",
        f"Floor (four uniform draws per point, nothing else): median {fmt_s(bt.median)} of {len(base)} runs "
        f"({samples_text(bt)}).",
        f"From the figure (`evaluate.figure_cloud`: the body's arrays, the sampler, each point's joint): "
        f"median {fmt_s(whole.median)}.",
        "No target in the issue: the ratio is reported, not judged.",
    ]
    return ReportedRow("3a", f"cloud sampling, {POINTS:,} points", "runtime.cloud.sample",
                       "numpy: 4 uniform draws per point", st, bt, "sampler / draws", ratio, "(no target)",
                       True, details)
