"""Each figure's `Cloud` (UsdGeom.Points) and `Sticks` (UsdGeom.BasisCurves) prims.

Both sit under the figure's SkelRoot and are rigidly skinned to its Skeleton: every point
has one joint (`primvars:skel:jointIndices`, element size 1) with weight 1, and the points
are authored in skeleton space at the bind pose (`bind[j] @ local`) with an identity
`primvars:skel:geomBindTransform`. UsdSkel's linear blend skinning then gives
`skel[j] @ inverse(bind[j]) @ bind[j] @ local = skel[j] @ local`, which is exactly what
`runtime.skinning.pose_points` computes from the same transforms.

`--bake` instead writes the posed points (and the cloud's normals, and the extents) at every
frame and no binding at all: no SkelBindingAPI, no skel primvars, no `skel:skeleton`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Gf, Sdf, UsdGeom, Vt

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Scene
from marionette_lang.runtime.evaluate import figure_cloud, figure_sticks, pose_figure
from marionette_lang.runtime.skeleton import Skeleton
from marionette_lang.runtime.skinning import pose_points, pose_vectors
from marionette_lang.usd.specs import attr

CLOUD_WIDTH = 0.006  # metres: the diameter of every cloud point
STICK_WIDTH = 0.01  # metres: the width of every stick

T = Sdf.ValueTypeNames


@dataclass(frozen=True)
class FigureGeometry:
    """A figure's cloud and sticks: points in their joints' frames, and at the bind pose."""

    cloud_local: np.ndarray  # (N, 3) float64, each point in its joint's frame
    cloud_joint: np.ndarray  # (N,) int, the joint each point follows (grouped in runs)
    cloud_normals: np.ndarray  # (N, 3) float64 unit, joint frame
    cloud_colors: np.ndarray  # (N, 3) float32 linear RGB
    stick_local: np.ndarray  # (2S, 3) float64: each stick's two ends, in its joint's frame
    stick_joint: np.ndarray  # (2S,) int
    stick_color: tuple[float, float, float]

    @property
    def cloud_count(self) -> int:
        return len(self.cloud_local)

    @property
    def stick_count(self) -> int:
        return len(self.stick_local) // 2


def figure_geometry(figure: Figure, skel: Skeleton) -> FigureGeometry:
    cloud, cloud_joint = figure_cloud(figure, skel)
    ends, stick_joint = figure_sticks(figure, skel)
    return FigureGeometry(cloud.local, cloud_joint, cloud.normals, cloud.colors.astype(np.float32),
                          ends.reshape(-1, 3), np.repeat(stick_joint, 2), figure.styles.cloud.bone)


def expected_counts(figure: Figure, skel: Skeleton) -> tuple[int, int]:
    """(cloud points, sticks) a figure's prims hold, without sampling the cloud."""
    ends, _ = figure_sticks(figure, skel)
    segs = figure.body.segments
    has_volume = any(s.parent >= 0 and s.radius > 0 for s in segs)
    return (figure.styles.cloud.points if has_volume else 0), len(ends)


def bake_fits(scene: Scene, budget: int | None, diags: Diagnostics) -> bool:
    """Whether `--bake` fits the memory budget (with the scene's own need); E052 if not."""
    from marionette_lang.compiler.budget import bake_bytes, bake_points, memory_budget_from_env, scene_bytes, size

    limit = budget if budget is not None else memory_budget_from_env()
    need = scene_bytes(scene) + bake_bytes(scene)
    if need <= limit:
        return True
    points = bake_points(scene)
    diags.error("E052", f"--bake: scene `{scene.name}` needs about {size(need)} for its per-frame points "
                f"({scene.frame_count} frames x {points:,} points), over the memory budget of {size(limit)}",
                scene.span, "compile without --bake (consumers with UsdSkel skin the points themselves), "
                "lower the clouds' `points`, shorten `frames`, or raise the budget with --memory-budget BYTES "
                "(or MARIONETTE_MEMORY_BUDGET)")
    return False


def _f32(a: np.ndarray) -> np.ndarray:
    """float32, contiguous, no negative zeros (so the text output shows no stray `-0`)."""
    return np.ascontiguousarray(a, dtype=np.float32) + np.float32(0)


def _extent(points: np.ndarray, width: float) -> Vt.Vec3fArray:
    """The bounds of `points` padded by half the width, as UsdGeom computes a points extent."""
    if len(points) == 0:  # an empty range, as UsdGeom computes it for no points
        big = np.finfo(np.float32).max
        return Vt.Vec3fArray.FromNumpy(np.array([[big] * 3, [-big] * 3], dtype=np.float32))
    pad = width / 2
    box = np.stack([points.min(axis=0) - pad, points.max(axis=0) + pad])
    return Vt.Vec3fArray.FromNumpy(_f32(box))


def _bind(prim: Sdf.PrimSpec, skeleton: Sdf.Path, joints: np.ndarray) -> None:
    """Rigid UsdSkel binding: one joint per point with weight 1, identity geomBindTransform."""
    prim.SetInfo("apiSchemas", Sdf.TokenListOp.CreateExplicit(["SkelBindingAPI"]))
    count = len(joints)
    attr(prim, "primvars:skel:geomBindTransform", T.Matrix4d, Gf.Matrix4d(1.0))
    attr(prim, "primvars:skel:jointIndices", T.IntArray,
         Vt.IntArray.FromNumpy(np.ascontiguousarray(joints, dtype=np.int32)),
         interpolation=UsdGeom.Tokens.vertex, element_size=1)
    attr(prim, "primvars:skel:jointWeights", T.FloatArray, Vt.FloatArray.FromNumpy(np.ones(count, np.float32)),
         interpolation=UsdGeom.Tokens.vertex, element_size=1)
    rel = Sdf.RelationshipSpec(prim, "skel:skeleton", False)
    rel.targetPathList.explicitItems = [skeleton]


def write_geometry(layer: Sdf.Layer, root: Sdf.PrimSpec, geo: FigureGeometry, bind: np.ndarray,
                   transforms: np.ndarray | None = None, times: list[float] | None = None) -> None:
    """`Cloud` and `Sticks` under the SkelRoot spec `root`; `bind` is (J, 4, 4) skeleton space.

    With `transforms` ((F, J, 4, 4) skeleton space, one per time in `times`) the prims are
    baked: posed points at every time, no skel binding."""
    skeleton = root.path.AppendChild("Skeleton")
    baked = transforms is not None
    cloud_bind = pose_points(geo.cloud_local, geo.cloud_joint, bind)
    cloud = Sdf.PrimSpec(root, "Cloud", Sdf.SpecifierDef, "Points")
    points = attr(cloud, "points", T.Point3fArray, Vt.Vec3fArray.FromNumpy(_f32(cloud_bind)))
    normals = attr(cloud, "normals", T.Normal3fArray,
                   Vt.Vec3fArray.FromNumpy(_f32(pose_vectors(geo.cloud_normals, geo.cloud_joint, bind))),
                   interpolation=UsdGeom.Tokens.vertex)
    # One width per point rather than a constant one: UsdGeom's own extent computation for
    # Points (UsdGeomPoints::ComputeExtent) takes only per-point widths.
    attr(cloud, "widths", T.FloatArray,
         Vt.FloatArray.FromNumpy(np.full(geo.cloud_count, CLOUD_WIDTH, dtype=np.float32)),
         interpolation=UsdGeom.Tokens.vertex)
    attr(cloud, "primvars:displayColor", T.Color3fArray, Vt.Vec3fArray.FromNumpy(_f32(geo.cloud_colors)),
         interpolation=UsdGeom.Tokens.vertex)
    extent = attr(cloud, "extent", T.Float3Array, _extent(cloud_bind, CLOUD_WIDTH))
    if baked:
        assert times is not None
        _bake(layer, points.path, extent.path, geo.cloud_local, geo.cloud_joint, CLOUD_WIDTH, transforms, times,
              (normals.path, geo.cloud_normals))
    else:
        _bind(cloud, skeleton, geo.cloud_joint)

    stick_bind = pose_points(geo.stick_local, geo.stick_joint, bind)
    sticks = Sdf.PrimSpec(root, "Sticks", Sdf.SpecifierDef, "BasisCurves")
    attr(sticks, "type", T.Token, UsdGeom.Tokens.linear, uniform=True)
    attr(sticks, "curveVertexCounts", T.IntArray, Vt.IntArray.FromNumpy(np.full(geo.stick_count, 2, np.int32)))
    points = attr(sticks, "points", T.Point3fArray, Vt.Vec3fArray.FromNumpy(_f32(stick_bind)))
    attr(sticks, "widths", T.FloatArray, Vt.FloatArray([STICK_WIDTH]), interpolation=UsdGeom.Tokens.constant)
    attr(sticks, "primvars:displayColor", T.Color3fArray, Vt.Vec3fArray([Gf.Vec3f(*geo.stick_color)]),
         interpolation=UsdGeom.Tokens.constant)
    extent = attr(sticks, "extent", T.Float3Array, _extent(stick_bind, STICK_WIDTH))
    if baked:
        assert times is not None
        _bake(layer, points.path, extent.path, geo.stick_local, geo.stick_joint, STICK_WIDTH, transforms, times)
    else:
        _bind(sticks, skeleton, geo.stick_joint)


def _bake(layer: Sdf.Layer, points: Sdf.Path, extent: Sdf.Path, local: np.ndarray, joints: np.ndarray,
          width: float, transforms: np.ndarray, times: list[float],
          normals: tuple[Sdf.Path, np.ndarray] | None = None) -> None:
    """Posed points (and normals) and their extent at every time: `--bake`'s per-frame samples."""
    set_sample = layer.SetTimeSample
    for t, m in zip(times, transforms, strict=True):
        posed = pose_points(local, joints, m)
        set_sample(points, t, Vt.Vec3fArray.FromNumpy(_f32(posed)))
        if normals is not None:
            set_sample(normals[0], t, Vt.Vec3fArray.FromNumpy(_f32(pose_vectors(normals[1], joints, m))))
        set_sample(extent, t, _extent(posed, width))


def posed_transforms(figure: Figure, frames: np.ndarray) -> np.ndarray:
    """(F, J, 4, 4) skeleton-space transforms: the runtime's, for `--bake`."""
    return pose_figure(figure, frames).transforms
