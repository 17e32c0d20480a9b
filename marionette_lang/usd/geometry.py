"""Each figure's `Cloud` and `Sticks`, made to play the same in pxr, Blender and TinyUSDZ (issue 15).

`Cloud` is an Xform under the figure's SkelRoot holding a tree of joint Xforms, nested as the
joints are, each moved by its joint's local transform (`xformOp:translate` float3 and
`xformOp:orient` quatd, a still value written once): any consumer then poses `skel[j] @ p` from
transforms alone, rigid skinning written out, which is what `runtime.skinning.pose_points`
computes (Blender skins only meshes, so a skinned Points stayed frozen there). Only joints that
move, or carry a joint that does, get an Xform; each holds a `UsdGeom.Points` with its segment's
points and those of the still joints below it (`rigid_anchors`), every point naming its joint.
`Sticks` is one `UsdGeom.BasisCurves`, a linear two-vertex curve per stick, whose ends (joints'
places) are sampled at every frame: one array a frame, where a prim per stick would make a
figure of 100,000 segments 100,000 prims. docs/usd.md "Cloud and Sticks" has the measurements
behind the choices.

`--bake` writes the cloud's children without transforms: a Points per segment, its posed points
(and normals, and extents) in skeleton space at every frame. The sticks are the same either way.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from pxr import Gf, Sdf, UsdGeom, Vt

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Scene
from marionette_lang.runtime.evaluate import figure_cloud, figure_sticks
from marionette_lang.runtime.rotations import continuous, matrix_quaternions
from marionette_lang.runtime.skeleton import Skeleton
from marionette_lang.runtime.skinning import runs
from marionette_lang.usd import held
from marionette_lang.usd.held import Held, write_held
from marionette_lang.usd.material import MATERIAL, bind_material, write_material
from marionette_lang.usd.specs import attr

CLOUD_WIDTH = 0.006  # metres: the diameter of every cloud point
STICK_WIDTH = 0.01  # metres: the width of every stick
XFORM_OPS = ("xformOp:translate", "xformOp:orient")
# The cloud's joint Xforms nest at most this deep: a deeper joint's Xform starts again under
# `Cloud`, moved by its skeleton-space transform, so `.usda` indentation (four spaces a level on
# every line, time samples included) stays bounded on a hostile 20,000-deep chain.
NEST_DEPTH = 32
ORIENT_DIGITS = 9  # decimals of the orientations' quaternions
JOINT_PRIMVAR = "primvars:marionette:joint"  # each cloud point's joint, an index into the Skeleton's joints

T = Sdf.ValueTypeNames


@dataclass(frozen=True)
class Part:
    """One cloud Points: the joint it rides on (and its segment's name) and its points, `[start, stop)`
    (baked, a segment's own; otherwise its joint's and those of the still joints it carries)."""

    name: str
    joint: int
    start: int
    stop: int


@dataclass(frozen=True)
class FigureGeometry:
    """A figure's cloud and sticks: points in their joints' frames, and the children they make."""

    cloud_local: np.ndarray  # (N, 3) float64, each point in its joint's frame
    cloud_joint: np.ndarray  # (N,) int, the joint each point follows (grouped in runs)
    cloud_normals: np.ndarray  # (N, 3) float64 unit, joint frame
    cloud_colors: np.ndarray  # (N, 3) float32 linear RGB
    stick_local: np.ndarray  # (2S, 3) float64: each stick's two ends, in its joint's frame
    stick_joint: np.ndarray  # (2S,) int
    stick_color: tuple[float, float, float]
    joint_names: tuple[str, ...]  # each joint's last path name: its segment's

    @property
    def cloud_count(self) -> int:
        return len(self.cloud_local)

    @property
    def stick_count(self) -> int:
        return len(self.stick_local) // 2

    def cloud_parts(self) -> list[Part]:
        return [Part(self.joint_names[j], j, a, b) for a, b, j in runs(self.cloud_joint)]



def figure_geometry(figure: Figure, skel: Skeleton) -> FigureGeometry:
    cloud, cloud_joint = figure_cloud(figure, skel)
    ends, stick_joint = figure_sticks(figure, skel)
    colour = figure.styles.stick.colour or figure.styles.cloud.bone
    return FigureGeometry(cloud.local, cloud_joint, cloud.normals, cloud.colors.astype(np.float32),
                          ends.reshape(-1, 3), np.repeat(stick_joint, 2), colour,
                          tuple(p.rsplit("/", 1)[-1] for p in skel.paths))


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
                scene.span, "compile without --bake (the default compile moves each segment's points by its "
                "transform), lower the clouds' `points`, shorten `frames`, or raise the budget with "
                "--memory-budget BYTES (or MARIONETTE_MEMORY_BUDGET)")
    return False


def _f32(a: np.ndarray) -> np.ndarray:
    """float32, contiguous, no negative zeros (so the text output shows no stray `-0`)."""
    return np.ascontiguousarray(a, dtype=np.float32) + np.float32(0)


def _vec3(a: np.ndarray) -> Vt.Vec3fArray:
    return Vt.Vec3fArray.FromNumpy(_f32(a))


def _extent(points: np.ndarray, width: float) -> Vt.Vec3fArray:
    """The bounds of `points` padded by half the width, as UsdGeom computes a points extent."""
    if len(points) == 0:  # an empty range, as UsdGeom computes it for no points
        big = np.finfo(np.float32).max
        return _vec3(np.array([[big] * 3, [-big] * 3]))
    pad = width / 2
    return _vec3(np.stack([points.min(axis=0) - pad, points.max(axis=0) + pad]))


def _rigid(m: np.ndarray, points: np.ndarray, translate: bool = True) -> np.ndarray:
    """`points` (N, 3) through one (4, 4) column-vector transform (or only its rotation)."""
    out = points @ m[:3, :3].T
    return out + m[:3, 3] if translate else out


class Motion:
    """What the cloud's joint Xforms and the sticks follow, made once per figure: each joint's
    local transform (the Xforms nest as the joints do) and its skeleton-space one (the sticks'
    ends, and a baked cloud)."""

    def __init__(self, translations: np.ndarray, rotations: np.ndarray, world: np.ndarray, times: list[float]):
        self.times = times
        self.world = world  # (F, J, 4, 4) float64
        self._translations = _f32(np.swapaxes(translations, 0, 1))  # (J, F, 3), local
        # Double quaternions: pxr turns a quatf orient into a matrix at float precision, which for a
        # joint turned 0.01 rad from its axis is off by 7e-6 (1e-15 from a quatd). Rounded to
        # ORIENT_DIGITS decimals (a rotation within 1e-9), so the text holds no 17-digit numbers.
        self._orients = np.ascontiguousarray(np.swapaxes(np.round(rotations, ORIENT_DIGITS), 0, 1)) + 0.0  # (J, F, 4)
        self._local: dict[int, tuple[Held, Held]] = {}  # joint -> (translate, orient), by `prepare`

    @cached_property
    def still(self) -> np.ndarray:
        """(J,) bool: the joints whose local transform never changes over the frames (as written)."""
        return held.still(self._translations) & held.still(self._orients)

    def prepare(self, joints: list[int]) -> None:
        """Hold the local translate and orient of `joints`, the ones given Xforms, in two passes
        over them all at once (a body's other joints are never asked for)."""
        translates = held.held_all(self._translations, Vt.Vec3fArray.FromNumpy, joints)
        orients = held.held_all(self._orients, Vt.QuatdArray.FromNumpy, joints)
        self._local = dict(zip(joints, zip(translates, orients, strict=True), strict=True))

    def translate(self, joint: int, skeleton_space: bool = False) -> Held:
        if skeleton_space:
            return held.held_all(_f32(self.world[None, :, joint, :3, 3]), Vt.Vec3fArray.FromNumpy)[0]
        return self._local[joint][0]

    def orient(self, joint: int, skeleton_space: bool = False) -> Held:
        if skeleton_space:
            quats = continuous(matrix_quaternions(self.world[:, joint, :3, :3]))
            return held.held_all(np.round(quats, ORIENT_DIGITS)[None] + 0.0, Vt.QuatdArray.FromNumpy)[0]
        return self._local[joint][1]


def _animate(layer: Sdf.Layer, prim: Sdf.PrimSpec, joint: int, move: Motion, skeleton_space: bool) -> None:
    """The joint's local (or skeleton-space) transform as `xformOp:translate` and
    `xformOp:orient`, held (see `Held`)."""
    times = np.asarray(move.times)
    write_held(layer, prim, XFORM_OPS[0], T.Float3, move.translate(joint, skeleton_space), times)
    write_held(layer, prim, XFORM_OPS[1], T.Quatd, move.orient(joint, skeleton_space), times)
    attr(prim, "xformOpOrder", T.TokenArray, Vt.TokenArray(list(XFORM_OPS)), uniform=True)


def _points(prim: Sdf.PrimSpec, points: np.ndarray, normals: np.ndarray, colors: np.ndarray,
            extent: Vt.Vec3fArray, joints: np.ndarray) -> tuple[Sdf.Path, Sdf.Path, Sdf.Path]:
    """A cloud Points' per-point arrays (float32, contiguous), the joint each point rides on
    (`primvars:marionette:joint`, an index into the Skeleton's `joints`) and its extent; the paths
    of its points, normals and extent."""
    # One width per point rather than a constant one: UsdGeom's own extent computation for
    # Points (UsdGeomPoints::ComputeExtent) takes only per-point widths.
    widths = np.full(len(points), CLOUD_WIDTH, dtype=np.float32)
    attr(prim, "widths", T.FloatArray, Vt.FloatArray.FromNumpy(widths), interpolation=UsdGeom.Tokens.vertex)
    attr(prim, "primvars:displayColor", T.Color3fArray, Vt.Vec3fArray.FromNumpy(colors),
         interpolation=UsdGeom.Tokens.vertex)
    attr(prim, JOINT_PRIMVAR, T.IntArray, Vt.IntArray.FromNumpy(np.ascontiguousarray(joints, dtype=np.int32)),
         interpolation=UsdGeom.Tokens.vertex)
    path = attr(prim, "points", T.Point3fArray, Vt.Vec3fArray.FromNumpy(points)).path
    normal_path = attr(prim, "normals", T.Normal3fArray, Vt.Vec3fArray.FromNumpy(normals),
                       interpolation=UsdGeom.Tokens.vertex).path
    return path, normal_path, attr(prim, "extent", T.Float3Array, extent).path


def _extents(local: np.ndarray, parts: list[Part], width: float) -> list[Vt.Vec3fArray]:
    """Each part's `_extent`, all in one pass (parts are runs of `local`, none empty)."""
    if not parts:
        return []
    starts = [p.start for p in parts]
    pad = width / 2
    low, high = np.minimum.reduceat(local, starts, axis=0), np.maximum.reduceat(local, starts, axis=0)
    boxes = _f32(np.stack([low - pad, high + pad], axis=1))
    return [Vt.Vec3fArray.FromNumpy(box) for box in boxes]


def _baked(layer: Sdf.Layer, cloud: Sdf.PrimSpec, geo: FigureGeometry, bind: np.ndarray, move: Motion) -> None:
    """`--bake`: a Points per segment straight under `Cloud`, posed in skeleton space at every time."""
    set_sample = layer.SetTimeSample
    for part in geo.cloud_parts():
        prim = Sdf.PrimSpec(cloud, part.name, Sdf.SpecifierDef, "Points")
        local, normals = geo.cloud_local[part.start:part.stop], geo.cloud_normals[part.start:part.stop]
        rest = _rigid(bind[part.joint], local)
        points, normal_path, extent = _points(prim, _f32(rest), _f32(_rigid(bind[part.joint], normals, False)),
                                              _f32(geo.cloud_colors[part.start:part.stop]),
                                              _extent(rest, CLOUD_WIDTH), np.full(len(local), part.joint))
        for t, m in zip(move.times, move.world[:, part.joint], strict=True):
            posed = _rigid(m, local)
            set_sample(points, t, _vec3(posed))
            set_sample(normal_path, t, _vec3(_rigid(m, normals, False)))
            set_sample(extent, t, _extent(posed, CLOUD_WIDTH))


def rigid_anchors(parents: np.ndarray, still: np.ndarray) -> np.ndarray:
    """Each joint's anchor: the joint itself where it, or any joint below it, moves against its
    parent (and the root); otherwise its parent's anchor. A subtree in which no joint ever moves
    against its parent is rigid with the joint it hangs from, so its points ride in that joint's
    Points, in that joint's frame: one prim for what never moves apart, not one a segment (a
    still figure of 100,000 segments is one Points). An anchor's parent is an anchor too."""
    up = parents.tolist()
    moves = (~still | (parents < 0)).tolist()
    for j in range(len(up) - 1, 0, -1):  # parents come before their children
        if moves[j] and up[j] >= 0:
            moves[up[j]] = True
    anchor = list(range(len(up)))
    for j, parent in enumerate(up):
        if not moves[j]:
            anchor[j] = anchor[parent]
    return np.array(anchor, dtype=np.int64)


def _anchored(geo: FigureGeometry, anchors: np.ndarray,
              world: np.ndarray) -> tuple[list[Part], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The cloud regrouped by anchor (anchors in joint order, each one's points in joint order):
    the parts, and per point its place and normal in its anchor's frame, colour and joint. A
    folded joint's points go through its constant transform from the anchor (`world` is one
    frame's, skeleton space); an anchor's own points are untouched."""
    joint = geo.cloud_joint
    order = np.argsort(anchors[joint], kind="stable")
    joint = joint[order]
    local, normals = geo.cloud_local[order], geo.cloud_normals[order]
    folded = anchors[joint] != joint
    if folded.any():
        a, j = anchors[joint[folded]], joint[folded]
        rot = world[a, :3, :3].swapaxes(-1, -2)  # the anchor's inverse rotation
        rel_r = rot @ world[j, :3, :3]
        rel_t = np.einsum("nij,nj->ni", rot, world[j, :3, 3] - world[a, :3, 3])
        local[folded] = np.einsum("nij,nj->ni", rel_r, local[folded]) + rel_t
        normals[folded] = np.einsum("nij,nj->ni", rel_r, normals[folded])
    parts = [Part(geo.joint_names[j], j, a, b) for a, b, j in runs(anchors[joint])]
    return parts, local, normals, geo.cloud_colors[order], joint


def _joint_tree(layer: Sdf.Layer, cloud: Sdf.PrimSpec, geo: FigureGeometry, parents: np.ndarray,
                move: Motion) -> None:
    """An Xform per anchor joint (`rigid_anchors`) with points in its subtree, nested as the
    joints are and moved by the joint's local transform, each holding first its Points (named
    after its segment, so unique among its siblings, the child segments' Xforms): a joint's
    constant offset from its parent is then written once, and only what turns is sampled. Past
    NEST_DEPTH levels a joint's Xform starts again under `Cloud`, with its skeleton-space
    transform."""
    anchors = rigid_anchors(parents, move.still)
    order, local, normals, colors, joints = _anchored(geo, anchors, move.world[0])
    parts = {p.joint: (i, p) for i, p in enumerate(order)}
    extents = _extents(local, order, CLOUD_WIDTH)
    local, normals, colors = _f32(local), _f32(normals), _f32(colors)
    depth = np.zeros(len(parents), dtype=np.int64)
    needed = np.zeros(len(parents), dtype=bool)
    for j in parts:
        while j >= 0 and not needed[j]:
            needed[j] = True
            j = int(parents[j])
    xforms = np.flatnonzero(needed).tolist()  # parents before children, siblings in order
    move.prepare(xforms)
    specs: dict[int, Sdf.PrimSpec] = {}
    for j in xforms:
        up = int(parents[j])
        depth[j] = 0 if up < 0 or depth[up] + 1 == NEST_DEPTH else depth[up] + 1
        restart = up >= 0 and depth[j] == 0
        parent = cloud if depth[j] == 0 else specs[up]
        specs[j] = xform = Sdf.PrimSpec(parent, geo.joint_names[j], Sdf.SpecifierDef, "Xform")
        _animate(layer, xform, j, move, restart)
        if j in parts:
            i, part = parts[j]
            span = slice(part.start, part.stop)
            _points(Sdf.PrimSpec(xform, geo.joint_names[j], Sdf.SpecifierDef, "Points"), local[span], normals[span],
                    colors[span], extents[i], joints[span])


def _posed(local: np.ndarray, joints: np.ndarray, world: np.ndarray) -> np.ndarray:
    """(N, 3) points in their joints' frames through (F, J, 4, 4) transforms: (F, N, 3)."""
    at = world[:, :, :3, 3][:, joints]
    if not local[:, :2].any():  # on the joints' z axes (the sticks' ends): the einsum's other terms are zeros
        return world[:, :, :3, 2][:, joints] * local[:, 2:] + at
    return np.einsum("fnij,nj->fni", world[:, :, :3, :3][:, joints], local) + at


def _sticks(layer: Sdf.Layer, root: Sdf.PrimSpec, geo: FigureGeometry, bind: np.ndarray, move: Motion,
            material: Sdf.Path) -> None:
    """`Sticks`: one BasisCurves of a linear two-vertex curve per stick, its points (each a joint's
    place, or a segment's distal end) at every time, baked or not: one array a frame, so a figure
    of 100,000 segments is one prim and not 100,000 (bench row 13c)."""
    prim = Sdf.PrimSpec(root, "Sticks", Sdf.SpecifierDef, "BasisCurves")
    bind_material(prim, material)
    attr(prim, "type", T.Token, UsdGeom.Tokens.linear, uniform=True)
    attr(prim, "curveVertexCounts", T.IntArray, Vt.IntArray.FromNumpy(np.full(geo.stick_count, 2, np.int32)))
    attr(prim, "widths", T.FloatArray, Vt.FloatArray([STICK_WIDTH]), interpolation=UsdGeom.Tokens.constant)
    attr(prim, "primvars:displayColor", T.Color3fArray, Vt.Vec3fArray([Gf.Vec3f(*geo.stick_color)]),
         interpolation=UsdGeom.Tokens.constant)
    rest = _posed(geo.stick_local, geo.stick_joint, bind[None])[0]
    points = attr(prim, "points", T.Point3fArray, _vec3(rest)).path
    extent = attr(prim, "extent", T.Float3Array, _extent(rest, STICK_WIDTH)).path
    set_sample = layer.SetTimeSample
    if geo.stick_count == 0:  # no stick: no samples, and UsdGeom's empty extent
        return
    posed = _f32(_posed(geo.stick_local, geo.stick_joint, move.world))
    low, high = posed.min(axis=1) - STICK_WIDTH / 2, posed.max(axis=1) + STICK_WIDTH / 2
    boxes = _f32(np.stack([low, high], axis=1))
    for t, frame, box in zip(move.times, posed, boxes, strict=True):
        set_sample(points, t, Vt.Vec3fArray.FromNumpy(frame))
        set_sample(extent, t, Vt.Vec3fArray.FromNumpy(box))


def write_geometry(layer: Sdf.Layer, root: Sdf.PrimSpec, geo: FigureGeometry, bind: np.ndarray, move: Motion,
                   parents: np.ndarray, bake: bool = False) -> None:
    """`Cloud` and `Sticks` under the SkelRoot spec `root`, and the `Looks/DisplayColor` material
    both are bound to; `bind` is (J, 4, 4) skeleton space, `parents` each joint's parent (-1 for
    the root), `move` every joint at every time."""
    material = root.path.AppendPath(MATERIAL)
    cloud = Sdf.PrimSpec(root, "Cloud", Sdf.SpecifierDef, "Xform")
    bind_material(cloud, material)
    if bake:
        _baked(layer, cloud, geo, bind, move)
    else:
        _joint_tree(layer, cloud, geo, parents, move)
    _sticks(layer, root, geo, bind, move, material)
    assert write_material(root) == material
