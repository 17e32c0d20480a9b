"""Row (b): vectorised forward kinematics against a naive per-frame, per-joint loop.

Input: the local transforms of one std.human figure of row (a)'s scene over its 9,000
frames (27 joints), built by `local_transforms`, so in the layout `world_transforms`
keeps. The baseline is the obvious loop over frames and joints, one 4x4 `@` per joint
and frame, given a C-contiguous copy of the same locals (its natural layout; it runs no
faster on the other). Both must agree to 1e-12.
"""

from __future__ import annotations

import numpy as np

from bench.large_scene import FRAMES, source
from bench.timing import Row, Timing, fmt_s, measure, samples_text, work_dir
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import Skeleton, skeleton

TARGET = 50.0  # at least this many times faster
ROUNDS = 5  # naive runs (under a second each)
VECTOR_PER_ROUND = 5


def naive_world(skel: Skeleton, local: np.ndarray) -> np.ndarray:
    """W[f, j] = W[f, parent(j)] @ L[f, j], one frame and one joint at a time."""
    frames, joints = local.shape[:2]
    world = np.empty((frames, joints, 4, 4))
    for f in range(frames):
        world[f, 0] = local[f, 0]
        for j in range(1, joints):
            world[f, j] = world[f, skel.parents[j]] @ local[f, j]
    return world


def inputs() -> tuple[Skeleton, np.ndarray]:
    path = work_dir("large_scene") / "big.mar"
    if not path.exists():
        path.write_text(source(), encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, "\n".join(diags.render(d) for d in diags.items)
    scene = program.scene("big")
    figure = scene.figures[0]
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    skel = skeleton(figure.body)
    seg_angles, root_at = sample_figure(figure, frames)
    return skel, local_transforms(skel, joint_angles(skel, seg_angles), root_at)


def run() -> Row:
    skel, local = inputs()
    contiguous = np.ascontiguousarray(local)
    frames, joints = local.shape[:2]
    assert frames == FRAMES
    fast = world_transforms(skel, local)  # also the warm-up
    slow = naive_world(skel, contiguous)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    error = float(np.abs(fast - slow).max())
    vec: list[float] = []
    naive: list[float] = []
    for _ in range(ROUNDS):
        naive += measure(lambda: naive_world(skel, contiguous), 1).samples
        vec += measure(lambda: world_transforms(skel, local), VECTOR_PER_ROUND, warmup=1).samples
    other = measure(lambda: world_transforms(skel, contiguous), VECTOR_PER_ROUND, warmup=1)
    vt, nt = Timing(tuple(vec)), Timing(tuple(naive))
    speedup = nt.median / vt.median
    products = frames * (joints - 1)
    details = [
        f"{frames:,} frames x {joints} joints: {products:,} joint transforms composed per run.",
        f"Agreement: largest difference {error:.1e} (asserted <= 1e-12).",
        f"Vectorised: median {fmt_s(vt.median)} of {len(vec)} runs ({samples_text(vt)}).",
        f"Naive: median {fmt_s(nt.median)} of {len(naive)} runs ({samples_text(nt)}), "
        f"{nt.median / products * 1e6:.2f} us per joint and frame.",
        f"Vectorised on a C-contiguous (F, J, 4, 4) input instead: median {fmt_s(other.median)} "
        f"({nt.median / other.median:.0f}x the naive loop); `local_transforms` output is the fast layout.",
    ]
    return Row("b", "forward kinematics, 9,000 frames x 27 joints", "fk.world_transforms (vectorised)",
               "per-frame, per-joint Python loop", vt, nt, "loop / vectorised", speedup, f">= {TARGET:g}x",
               speedup >= TARGET, details)
