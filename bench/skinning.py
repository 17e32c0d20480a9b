"""Row (3b): posing a 100,000-point cloud at every frame, ours against pxr's own skinning.

Input: examples/wave.mar's scene (60 frames, one std.human figure waving) with the cloud
raised to 100,000 points, compiled to `.usdc` by `marionette compile`. Both sides start from
the animation and end with every frame's posed points:

- ours: `runtime.evaluate.pose_figure` over all frames (inbetweening and forward kinematics,
  vectorised over frames), then `runtime.skinning.pose_points` frame after frame, as the
  preview and the renderer pose the cloud;
- pxr: for each frame, the Skeleton's `UsdSkel.SkeletonQuery.ComputeSkinningTransforms` and
  `UsdSkel.SkinningQuery.ComputeSkinnedPoints` on a fresh copy of the cloud's bind-pose points
  (it skins in place; `Vt.Vec3fArray(rest)` is the cheapest copy pxr offers from Python). Since
  issue 15 the compiled file moves each segment's points by its own transform and binds nothing
  to the skeleton, so the bench adds the rigidly skinned cloud the file used to hold (the same
  points at the bind pose, one joint and weight 1 each) to the compiled stage in memory.

Checked: the two agree within 1e-5 m at every frame. Target (issue 3): ours within 2x of pxr's.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

from bench.cloud import THESIS
from bench.timing import Row, Timing, fmt_s, measure, samples_text, work_dir
from marionette_lang import cli
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.runtime.evaluate import figure_cloud, pose_figure
from marionette_lang.runtime.skinning import pose_points

POINTS = 100_000
TARGET = 2.0  # ours / pxr at most this
ROUNDS = 7
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "wave.mar"


def source() -> str:
    """wave.mar with its scene's cloud raised to POINTS points."""
    text = EXAMPLE.read_text(encoding="utf-8")
    text, n = re.subn(r"style cloud \{ points \d+", f"style cloud {{ points {POINTS}", text)
    assert n == 1, "examples/wave.mar no longer says `style cloud { points N ... }`"
    return text


def _skinned_cloud(stage: Usd.Stage, figure: str, bind_points: np.ndarray, owner: np.ndarray) -> None:
    """`<figure>/SkinnedCloud`, in the session layer: the points at the bind pose, rigidly skinned
    (one joint, weight 1, identity geomBindTransform), as compiles before issue 15 wrote the cloud."""
    stage.SetEditTarget(stage.GetSessionLayer())
    points = UsdGeom.Points.Define(stage, f"{figure}/SkinnedCloud")
    points.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(bind_points, dtype=np.float32)))
    binding = UsdSkel.BindingAPI.Apply(points.GetPrim())
    binding.CreateSkeletonRel().SetTargets([f"{figure}/Skeleton"])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray.FromNumpy(owner.astype(np.int32)))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray.FromNumpy(np.ones(len(owner), np.float32)))
    binding.CreateGeomBindTransformAttr().Set(Gf.Matrix4d(1.0))


def run() -> Row:
    work = work_dir("skinning")
    src, out = work / "wave.mar", work / "wave.usdc"
    src.write_text(source(), encoding="utf-8")
    with contextlib.redirect_stderr(io.StringIO()) as log:
        status = cli.main(["compile", str(src), "-o", str(out)])
    assert status == 0, log.getvalue()
    program = compile_path(src, Diagnostics())
    assert program is not None
    scene = program.scene("wave")
    figure = scene.figures[0]
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    count = len(frames)

    # Ours: the figure's cloud in its joints' frames (sampled once, as the runtime keeps it).
    skel = pose_figure(figure, frames[:1]).skel
    cloud, owner = figure_cloud(figure, skel)
    local = cloud.local
    assert len(local) == POINTS

    def ours(keep: list[np.ndarray] | None = None) -> None:
        """Every frame's points, each dropped after its frame (as a player does) unless kept."""
        transforms = pose_figure(figure, frames).transforms
        for i in range(count):
            points = pose_points(local, owner, transforms[i])
            if keep is not None:
                keep.append(points)

    # pxr: the skinning query of the same cloud, bound to the compiled file's skeleton.
    stage = Usd.Stage.Open(str(out))
    bind_points = pose_points(local, owner, pose_figure(figure, frames[:1]).bind)
    _skinned_cloud(stage, f"/{scene.name}/{figure.name}", bind_points, owner)
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(f"/{scene.name}/{figure.name}"))
    cache.Populate(root, Usd.PrimDefaultPredicate)
    binding = cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate)[0]
    skel_query = cache.GetSkelQuery(binding.GetSkeleton())
    query = next(q for q in binding.GetSkinningTargets() if q.GetPrim().GetName() == "SkinnedCloud")
    rest = UsdGeom.Points(query.GetPrim()).GetPointsAttr().Get()
    times = frames.tolist()

    def pxr(keep: list[Vt.Vec3fArray] | None = None) -> None:
        for t in times:
            xforms = skel_query.ComputeSkinningTransforms(t)
            points = Vt.Vec3fArray(rest)
            query.ComputeSkinnedPoints(xforms, points, t)
            if keep is not None:
                keep.append(points)

    a: list[np.ndarray] = []
    b: list[Vt.Vec3fArray] = []
    ours(a)
    pxr(b)
    error = max(float(np.abs(np.asarray(p, dtype=np.float64) - q).max()) for p, q in zip(b, a, strict=True))
    assert error < 1e-5, f"pxr and the runtime disagree by {error:.2e} m"
    del a, b

    sub: list[float] = []
    base: list[float] = []
    for _ in range(ROUNDS):
        sub += measure(ours, 1, warmup=1).samples
        base += measure(pxr, 1, warmup=1).samples
    st, bt = Timing(tuple(sub)), Timing(tuple(base))
    transforms = pose_figure(figure, frames).transforms
    fk = measure(lambda: pose_figure(figure, frames), 5, warmup=1)

    def pose_only() -> None:
        for i in range(count):
            pose_points(local, owner, transforms[i])

    one = measure(pose_only, 5, warmup=1)
    xf_all = [skel_query.ComputeSkinningTransforms(t) for t in times]

    def skin_only() -> None:
        for x, t in zip(xf_all, times, strict=True):
            query.ComputeSkinnedPoints(x, Vt.Vec3fArray(rest), t)

    skin = measure(skin_only, 5, warmup=1)
    ratio = st.median / bt.median
    per = st.median / count
    details = [
        f"{THESIS} Ours poses this cloud in {fmt_s(per)} a frame.",
        f"Scene: examples/wave.mar, {count} frames, one std.human figure ({skel.size} joints), cloud of "
        f"{POINTS:,} points in {len(np.unique(owner))} joint runs; compiled to "
        f"{out.stat().st_size / 1e6:.1f} MB .usdc.",
        f"Agreement: largest difference between pxr's skinned points and ours over all frames {error:.1e} m "
        "(asserted < 1e-5).",
        f"Ours, all {count} frames (pose_figure, then pose_points each frame): median {fmt_s(st.median)} "
        f"of {len(sub)} runs ({samples_text(st)}), {fmt_s(per)} a frame.",
        f"pxr, all {count} frames (ComputeSkinningTransforms, copy, ComputeSkinnedPoints each frame): median "
        f"{fmt_s(bt.median)} of {len(base)} runs ({samples_text(bt)}), {fmt_s(bt.median / count)} a frame.",
        f"Split: our kinematics for all frames {fmt_s(fk.median)}, our posing alone {fmt_s(one.median / count)} "
        f"a frame; pxr's skinning alone (transforms precomputed) {fmt_s(skin.median / count)} a frame.",
    ]
    return Row("3b", f"posing a {POINTS:,}-point cloud, {count} frames", "runtime (pose_figure + pose_points)",
               "pxr UsdSkel skinning query", st, bt, "ours / pxr", ratio, f"<= {TARGET:g}x", ratio <= TARGET,
               details)
