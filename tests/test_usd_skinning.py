"""The `Cloud` and `Sticks` prims: pxr's evaluation of them against our runtime, and `--bake`.

Every example is compiled through the command line (default, and with `--bake`) and read back
with pxr. `Cloud` is an Xform holding one Points per segment, each moved by its joint's
transform (issue 15: Blender and TinyUSDZ evaluate transforms, not the skinning of points);
`Sticks` is one BasisCurves whose ends are sampled at every frame. The acceptance line of issue
3 stays: pxr's evaluation of the points (each prim's points at the frame through its transform)
equals the runtime's posed points (`runtime.skinning.pose_points` with `runtime.evaluate`'s
transforms) within 1e-5 m at every frame. The cloud's properties (determinism, volume shares,
colours, normals) are checked on the file, against numbers this file works out from the body.
"""

from __future__ import annotations

import itertools
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, UsdValidation

from marionette_lang.cli import main as cli_main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Scene
from marionette_lang.runtime.evaluate import Posed, figure_cloud, figure_sticks, pose_figure
from marionette_lang.runtime.skinning import pose_points, pose_vectors
from marionette_lang.usd.geometry import JOINT_PRIMVAR

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.mar"))
TOL = 1e-5  # metres: the acceptance line
PRIMS = ("Cloud", "Sticks")

assert EXAMPLES, "no examples/*.mar found"


def compile_scene(src: Path) -> Scene:
    diags = Diagnostics()
    program = compile_path(src, diags)
    assert program is not None, [diags.render(d) for d in diags.items]
    return program.scene(program.root_scenes[0])


@dataclass
class Runtime:
    """Our runtime's view of one figure: transforms over the scene's frames, and each prim's
    points in their joints' frames."""

    figure: Figure
    posed: Posed
    local: dict[str, tuple[np.ndarray, np.ndarray]]  # prim -> (points, joint of each)
    normals: np.ndarray  # the cloud's normals in their joints' frames

    def points(self, prim: str, index: int) -> np.ndarray:
        local, owner = self.local[prim]
        return pose_points(local, owner, self.posed.transforms[index])


def runtime(figure: Figure, frames: np.ndarray) -> Runtime:
    posed = pose_figure(figure, frames)
    cloud, cloud_joint = figure_cloud(figure, posed.skel)
    ends, stick_joint = figure_sticks(figure, posed.skel)
    return Runtime(figure, posed, {"Cloud": (cloud.local, cloud_joint),
                                   "Sticks": (ends.reshape(-1, 3), np.repeat(stick_joint, 2))}, cloud.normals)


@dataclass
class Example:
    src: Path
    scene: Scene
    frames: np.ndarray
    figures: dict[str, Runtime]
    skinned: Path  # .usda
    baked: Path  # .usda, --bake
    baked_crate: Path  # .usdc, --bake


@pytest.fixture(scope="module", params=EXAMPLES, ids=[p.stem for p in EXAMPLES])
def example(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Example:
    src: Path = request.param
    out = tmp_path_factory.mktemp(src.stem)
    paths = (out / f"{src.stem}.usda", out / f"{src.stem}.baked.usda", out / f"{src.stem}.baked.usdc")
    assert cli_main(["compile", str(src), "-o", str(paths[0])]) == 0
    assert cli_main(["compile", str(src), "--bake", "-o", str(paths[1])]) == 0
    assert cli_main(["compile", str(src), "--bake", "-o", str(paths[2])]) == 0
    scene = compile_scene(src)
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    figures = {f.name: runtime(f, frames) for f in scene.figures}
    return Example(src, scene, frames, figures, *paths)


def prim_path(ex: Example, figure: str, prim: str) -> str:
    return f"/{ex.scene.name}/{figure}/{prim}"


def vec3(value: object) -> np.ndarray:
    return np.array(value, dtype=np.float64).reshape(-1, 3)


def children(stage: Usd.Stage, figure: str, prim: str) -> list[Usd.Prim]:
    """The prims holding a figure's cloud (the Points under `Cloud`, one a segment, in segment
    order: each in its joint's Xform, or baked, straight under `Cloud`) or sticks (`Sticks`
    itself, one BasisCurves); `figure` is the SkelRoot's path."""
    scope = stage.GetPrimAtPath(f"{figure}/{prim}")
    if prim == "Sticks":
        assert scope.GetTypeName() == "BasisCurves", f"{figure}/Sticks is a BasisCurves"
        return [scope]
    assert scope and scope.GetTypeName() == "Xform", f"{figure}/{prim} is an Xform"
    return [p for p in Usd.PrimRange(scope) if p.IsA(UsdGeom.Points)]


def stick_joints(stage: Usd.Stage, figure: str) -> list[int]:
    """The joint each stick starts at, from the Skeleton's bindTransforms and the sticks' bind-pose
    points (their default): the joint at its start, whose child joint (or end joint) is at its end."""
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{figure}/Skeleton"))
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    where = np.array(skel.GetBindTransformsAttr().Get())[:, 3, :3]  # row-vector matrices
    ends = vec3(UsdGeom.BasisCurves(stage.GetPrimAtPath(f"{figure}/Sticks")).GetPointsAttr().Get()).reshape(-1, 2, 3)
    out = []
    for a, b in ends:
        found = [j for j in range(len(joints)) if np.allclose(a, where[j], atol=1e-6)
                 and any(np.allclose(b, where[k], atol=1e-6) for k, p in enumerate(joints)
                         if p.rsplit("/", 1)[0] == joints[j])]
        assert found, f"{figure}: a stick from {a} to {b} runs between no joint and its child"
        out.append(found[0])
    return out


def joint_index(stage: Usd.Stage, figure: str) -> dict[str, int]:
    """Each joint's last path name (its segment's) -> its index in the Skeleton's joints."""
    joints = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{figure}/Skeleton")).GetJointsAttr().Get()
    return {str(j).rsplit("/", 1)[-1]: i for i, j in enumerate(joints)}


def file_joints(stage: Usd.Stage, figure: str) -> np.ndarray:
    """Each cloud point's joint (`primvars:marionette:joint`, an index into the Skeleton's
    joints), Points after Points as a depth-first walk of `Cloud` meets them."""
    return np.concatenate([np.array(c.GetAttribute(JOINT_PRIMVAR).Get(), dtype=np.int64)
                           for c in children(stage, figure, "Cloud")] or [np.zeros(0, np.int64)])


def runtime_order(stage: Usd.Stage, figure: str) -> np.ndarray:
    """The permutation taking the file's cloud points to the runtime's order, by joint: a still
    subtree's points ride in the Points of the joint it hangs from (`usd.geometry.rigid_anchors`),
    after that joint's own, so the file groups them by Points; each joint's points keep their order."""
    return np.argsort(file_joints(stage, figure), kind="stable")


def owners(stage: Usd.Stage, figure: str, prim: str) -> np.ndarray:
    """The joint each cloud point follows, in the runtime's order."""
    return file_joints(stage, figure)[runtime_order(stage, figure)]


def evaluated(stage: Usd.Stage, figure: str, prim: str, frame: float, attr: str = "points") -> np.ndarray:
    """pxr's evaluation of the children's points (or normals, rotated only) at `frame`, in the
    SkelRoot's space: each child's authored values through its transform relative to the figure;
    the cloud's in the runtime's order."""
    cache, root = UsdGeom.XformCache(Usd.TimeCode(frame)), stage.GetPrimAtPath(figure)
    out = []
    for child in children(stage, figure, prim):
        m = np.array(cache.ComputeRelativeTransform(child, root)[0])  # row vectors
        values = vec3(child.GetAttribute(attr).Get(Usd.TimeCode(frame)))
        out.append(values @ m[:3, :3] + (m[3, :3] if attr == "points" else 0.0))
    if not out:
        return np.zeros((0, 3))
    return np.concatenate(out)[runtime_order(stage, figure)] if prim == "Cloud" else np.concatenate(out)


# ------------------------------------------------------------------------------------------------
# The acceptance line: pxr's evaluation equals our runtime's posed points at every frame
# ------------------------------------------------------------------------------------------------

def test_transforms_pose_the_points_as_the_runtime_at_every_frame(example: Example) -> None:
    stage = Usd.Stage.Open(str(example.skinned))
    checked = 0
    for name, rt in example.figures.items():
        figure = f"/{example.scene.name}/{name}"
        for prim_name in PRIMS:
            if prim_name == "Cloud":
                assert np.array_equal(owners(stage, figure, prim_name), rt.local[prim_name][1])
            else:
                assert np.array_equal(np.repeat(stick_joints(stage, figure), 2), rt.local[prim_name][1])
            assert len(rt.local[prim_name][0]) > 0
            for i, frame in enumerate(example.frames):
                err = np.abs(evaluated(stage, figure, prim_name, frame) - rt.points(prim_name, i)).max()
                assert err < TOL, f"{name}/{prim_name} frame {frame}: pxr and runtime differ by {err:.2e} m"
                checked += 1
    assert checked == len(example.figures) * len(PRIMS) * len(example.frames)


def test_normals_turn_with_their_joints_at_every_frame(example: Example) -> None:
    stage = Usd.Stage.Open(str(example.skinned))
    for name, rt in example.figures.items():
        owner = rt.local["Cloud"][1]
        for i, frame in enumerate(example.frames):
            want = pose_vectors(rt.normals, owner, rt.posed.transforms[i])
            got = evaluated(stage, f"/{example.scene.name}/{name}", "Cloud", frame, "normals")
            assert np.abs(got - want).max() < TOL, f"{name} normals at frame {frame}"


def test_no_prim_is_left_to_usdskel_skinning(example: Example, tmp_path: Path) -> None:
    """Nothing is bound to the skeleton, so a UsdSkel consumer poses the points only through
    their transforms, as every other one does: `UsdSkel.BakeSkinning` finds nothing to skin."""
    stage = Usd.Stage.Open(str(example.skinned))
    cache = UsdSkel.Cache()
    for name in example.figures:
        root = UsdSkel.Root(stage.GetPrimAtPath(f"/{example.scene.name}/{name}"))
        cache.Populate(root, Usd.PrimDefaultPredicate)
        targets = [q for b in cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate) for q in b.GetSkinningTargets()]
        assert targets == []
    copy = tmp_path / example.skinned.name
    shutil.copy(example.skinned, copy)
    baked = Usd.Stage.Open(str(copy))

    def samples() -> dict[str, list[float]]:
        return {str(p.GetPath()): UsdGeom.PointBased(p).GetPointsAttr().GetTimeSamples()
                for p in baked.Traverse() if p.IsA(UsdGeom.PointBased)}

    before = samples()
    UsdSkel.BakeSkinning(baked.Traverse())
    assert samples() == before, "UsdSkel skinned a prim"


# ------------------------------------------------------------------------------------------------
# The prims: types, transforms, array sizes, extents, the material
# ------------------------------------------------------------------------------------------------

def test_prims_and_transforms(example: Example) -> None:
    stage = Usd.Stage.Open(str(example.skinned))
    frames = example.frames.tolist()
    for name, rt in example.figures.items():
        figure = f"/{example.scene.name}/{name}"
        root = stage.GetPrimAtPath(figure)
        assert [c.GetName() for c in root.GetChildren()] == ["Skeleton", *PRIMS, "Looks"]
        segments = [s.name for s in rt.figure.body.segments]
        cloud, sticks = children(stage, figure, "Cloud"), children(stage, figure, "Sticks")
        # One child per segment with points, named after it, in segment order.
        names = [c.GetName() for c in cloud]
        assert names == sorted(names, key=segments.index) and len(set(names)) == len(names)
        count = len(rt.local["Sticks"][0]) // 2
        (curves,) = (UsdGeom.BasisCurves(p) for p in sticks)
        assert curves.GetTypeAttr().Get() == UsdGeom.Tokens.linear
        assert list(curves.GetCurveVertexCountsAttr().Get()) == [2] * count
        assert curves.GetWidthsInterpolation() == UsdGeom.Tokens.constant and curves.GetWidthsAttr().Get()[0] > 0
        # The sticks' ends are sampled at every frame, each frame's extent with them; no transform.
        assert curves.GetOrderedXformOps() == [] and curves.GetPrim().GetAppliedSchemas() == ["MaterialBindingAPI"]
        assert curves.GetPointsAttr().GetTimeSamples() == frames == curves.GetExtentAttr().GetTimeSamples()
        for frame in frames:
            computed = UsdGeom.Curves.ComputeExtent(curves.GetPointsAttr().Get(frame), curves.GetWidthsAttr().Get())
            assert np.allclose(np.array(curves.GetExtentAttr().Get(frame)), np.array(computed), atol=1e-6)
        n = len(rt.local["Cloud"][0])
        assert n == rt.figure.styles.cloud.points
        total = 0
        for part in cloud:
            points = UsdGeom.Points(part)
            k = len(points.GetPointsAttr().Get())
            total += k
            assert len(points.GetNormalsAttr().Get()) == k and points.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
            color = UsdGeom.PrimvarsAPI(part).GetPrimvar("displayColor")
            assert color.GetInterpolation() == UsdGeom.Tokens.vertex and len(color.Get()) == k
            assert points.GetWidthsInterpolation() == UsdGeom.Tokens.vertex and len(points.GetWidthsAttr().Get()) == k
            assert min(points.GetWidthsAttr().Get()) > 0
        assert total == n
        joints = joint_index(stage, figure)
        for part in cloud:
            geom = UsdGeom.PointBased(part)
            assert part.GetAppliedSchemas() == []
            assert not [p for p in part.GetPropertyNames() if p.startswith(("skel:", "primvars:skel:"))]
            # Not moved itself: its joint's Xform, of the same name, moves it.
            assert geom.GetOrderedXformOps() == [] and part.GetParent().GetName() == part.GetName()
            # The authored extent bounds the points in the prim's own space, as UsdGeom computes it.
            points, widths = geom.GetPointsAttr().Get(), UsdGeom.Points(part).GetWidthsAttr().Get()
            computed = UsdGeom.Points.ComputeExtent(points, widths)
            assert computed is not None
            assert np.allclose(np.array(geom.GetExtentAttr().Get()), np.array(computed), atol=1e-6)
            plugin = UsdGeom.Boundable.ComputeExtentFromPlugins(UsdGeom.Boundable(part), Usd.TimeCode.Default())
            assert np.allclose(np.array(geom.GetExtentAttr().Get()), np.array(plugin), atol=1e-6)
        xforms = [p for p in Usd.PrimRange(stage.GetPrimAtPath(f"{figure}/Cloud")) if p.IsA(UsdGeom.Xform)][1:]
        # The joints' Xforms nest as the joints do, each named after its joint.
        assert xforms and all(x.GetName() in joints for x in xforms)
        assert [x.GetName() for x in xforms] == sorted((x.GetName() for x in xforms), key=joints.__getitem__)
        for x in xforms:
            parent = x.GetParent()
            assert parent.GetName() == "Cloud" or parent.GetName() in joints
            # Moved by translate then orient and nothing else: a float translation, a double
            # orientation (pxr evaluates a quatf at float precision), each held (see
            # `_check_ops` in usd/selfcheck.py): a default, or samples at frames from the first
            # to the last.
            ops = UsdGeom.Xformable(x).GetOrderedXformOps()
            assert [op.GetOpType() for op in ops] == [UsdGeom.XformOp.TypeTranslate, UsdGeom.XformOp.TypeOrient]
            precision = UsdGeom.XformOp
            assert [op.GetPrecision() for op in ops] == [precision.PrecisionFloat, precision.PrecisionDouble]
            for op in ops:
                times = op.GetTimeSamples()
                assert (not times and op.GetAttr().HasAuthoredValue()) or \
                    (times[0] == frames[0] and times[-1] == frames[-1] and set(times) <= set(frames))
            assert abs(ops[1].Get(frames[0]).GetLength() - 1) < 1e-6


def test_still_values_are_written_once(example: Example) -> None:
    """An xform op whose value never changes has a default and no samples (every joint's offset
    from its parent, but the root's); a sampled one drops the frames inside a run of equal values."""
    stage = Usd.Stage.Open(str(example.skinned))
    frames = example.frames.tolist()
    for name in example.figures:
        xforms = [p for p in Usd.PrimRange(stage.GetPrimAtPath(f"/{example.scene.name}/{name}/Cloud"))
                  if p.IsA(UsdGeom.Xform)][1:]
        for x in xforms[1:]:  # the root joint's Xform comes first
            assert UsdGeom.Xformable(x).GetOrderedXformOps()[0].GetTimeSamples() == [], x.GetPath()
        for x in xforms:
            for op in UsdGeom.Xformable(x).GetOrderedXformOps():
                times = op.GetTimeSamples()
                if not times:
                    continue
                # The authored samples, exact (pxr's interpolation between two equal values may
                # differ from them in the last bit): across each gap the two samples are equal, and
                # each frame inside is that value; a sample inside differs from a neighbour.
                authored = {t: op.Get(t) for t in times}
                full = {}
                for a, b in itertools.pairwise(times):
                    assert b - a == 1 or authored[a] == authored[b], f"{op.GetAttr().GetPath()} {a}..{b}"
                    full.update({t: authored[a] for t in frames if a <= t < b})
                full[times[-1]] = authored[times[-1]]
                for t in times[1:-1]:
                    assert not (full[t - 1] == full[t] == full[t + 1]), f"{op.GetAttr().GetPath()} at {t}"


def test_orientations_are_sign_continuous(example: Example) -> None:
    """Consecutive samples of each orient lie in one hemisphere, so a consumer interpolating
    between frames turns the short way."""
    stage = Usd.Stage.Open(str(example.skinned))
    for name in example.figures:
        for x in Usd.PrimRange(stage.GetPrimAtPath(f"/{example.scene.name}/{name}/Cloud")):
            if not x.IsA(UsdGeom.Xform) or x.GetName() == "Cloud":
                continue
            op = UsdGeom.Xformable(x).GetOrderedXformOps()[1]
            q = np.array([[*op.Get(t).GetImaginary(), op.Get(t).GetReal()] for t in op.GetTimeSamples()])
            assert len(q) < 2 or np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0), x.GetPath()


def test_material_reads_display_color(example: Example) -> None:
    """A UsdPreviewSurface whose diffuseColor comes from the `displayColor` primvar, bound to the
    cloud and the sticks (and so to every child of theirs)."""
    stage = Usd.Stage.Open(str(example.skinned))
    for name, rt in example.figures.items():
        figure = f"/{example.scene.name}/{name}"
        material = UsdShade.Material(stage.GetPrimAtPath(f"{figure}/Looks/DisplayColor"))
        assert material
        surface = material.ComputeSurfaceSource()[0]
        assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
        (source,) = surface.GetInput("diffuseColor").GetConnectedSources()[0]
        reader = UsdShade.Shader(source.source.GetPrim())
        assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float3" and source.sourceName == "result"
        assert reader.GetInput("varname").Get() == "displayColor"
        for prim in PRIMS:
            for part in {stage.GetPrimAtPath(f"{figure}/{prim}"), *children(stage, figure, prim)}:
                bound, _ = UsdShade.MaterialBindingAPI(part).ComputeBoundMaterial()
                assert bound.GetPath() == material.GetPath(), part.GetPath()
        want = rt.figure.styles.stick.colour or rt.figure.styles.cloud.bone
        for stick in children(stage, figure, "Sticks"):
            color = UsdGeom.PrimvarsAPI(stick).GetPrimvar("displayColor")
            assert color.GetInterpolation() == UsdGeom.Tokens.constant
            assert np.allclose(np.array(color.Get()), [want], atol=1e-6)


def test_sticks_run_from_joint_to_distal_end(example: Example) -> None:
    """Each stick starts at its segment's joint and ends where a child joint (or the end joint)
    sits, in the bind pose (the points' default), read from the Skeleton's bindTransforms, not
    from the runtime; they are the segments with a length, in segment order."""
    stage = Usd.Stage.Open(str(example.skinned))
    for name, rt in example.figures.items():
        figure = f"/{example.scene.name}/{name}"
        assert stick_joints(stage, figure) == rt.local["Sticks"][1][::2].tolist()


# ------------------------------------------------------------------------------------------------
# Validators, with and without --bake; --bake's points and its missing binding
# ------------------------------------------------------------------------------------------------

def _validation_report(path: Path) -> tuple[list[str], list[str]]:
    stage = Usd.Stage.Open(str(path))
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    found = ctx.Validate(stage)
    kinds = UsdValidation.ValidationErrorType
    errors = [f"{e.GetName()}: {e.GetMessage()}" for e in found if e.GetType() == kinds.Error]
    warnings = [f"{e.GetName()}: {e.GetMessage()}" for e in found if e.GetType() == kinds.Warn]
    return errors, warnings


@pytest.mark.parametrize("which", ["skinned", "baked", "baked_crate"])
def test_usd_validation_reports_no_errors(example: Example, which: str) -> None:
    errors, warnings = _validation_report(getattr(example, which))
    assert not errors and not warnings, errors + warnings


def test_validation_is_not_vacuous_for_the_binding(example: Example, tmp_path: Path) -> None:
    """A control: a material binding left on the cloud without its MaterialBindingAPI (a
    half-removed binding) is reported, so the clean reports above mean something."""
    layer = Sdf.Layer.CreateNew(str(tmp_path / "damaged.usda"))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(example.skinned)))
    figure = example.scene.figures[0].name
    layer.GetPrimAtPath(prim_path(example, figure, "Cloud")).ClearInfo("apiSchemas")
    assert layer.Save()
    errors, _ = _validation_report(tmp_path / "damaged.usda")
    assert any("MaterialBindingAPI" in e for e in errors), errors


@pytest.mark.parametrize("which", ["baked", "baked_crate"])
def test_bake_writes_runtime_points_every_frame_and_no_transforms(example: Example, which: str) -> None:
    stage = Usd.Stage.Open(str(getattr(example, which)))
    frames = example.frames.tolist()
    for name, rt in example.figures.items():
        figure = f"/{example.scene.name}/{name}"
        root = stage.GetPrimAtPath(figure)
        assert root.GetTypeName() == "SkelRoot", "the skeleton and its animation stay"
        assert UsdSkel.Skeleton(root.GetChild("Skeleton"))
        assert np.array_equal(owners(stage, figure, "Cloud"), rt.local["Cloud"][1])
        for prim_name in PRIMS:
            for part in children(stage, figure, prim_name):
                assert part.GetAppliedSchemas() == ([] if prim_name == "Cloud" else ["MaterialBindingAPI"])
                props = [p.GetName() for p in part.GetAuthoredProperties()]
                assert not [p for p in props if p.startswith(("skel:", "primvars:skel:", "xformOp"))], props
                geom = UsdGeom.PointBased(part)
                assert geom.GetPointsAttr().GetTimeSamples() == frames
                assert geom.GetExtentAttr().GetTimeSamples() == frames
                for frame in frames:
                    points = vec3(geom.GetPointsAttr().Get(frame))
                    box = np.array(geom.GetExtentAttr().Get(frame))
                    assert np.all(box[0] <= points.min(axis=0)) and np.all(box[1] >= points.max(axis=0))
            for i, frame in enumerate(frames):
                got = evaluated(stage, figure, prim_name, frame)
                assert np.abs(got - rt.points(prim_name, i)).max() < TOL, f"{name}/{prim_name} {frame}"
        for part in children(stage, figure, "Cloud"):
            assert UsdGeom.PointBased(part).GetNormalsAttr().GetTimeSamples() == frames
        for i, frame in enumerate(frames):
            want = pose_vectors(rt.normals, rt.local["Cloud"][1], rt.posed.transforms[i])
            assert np.abs(evaluated(stage, figure, "Cloud", frame, "normals") - want).max() < TOL


def test_bake_over_the_memory_budget_is_rejected_before_writing(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    src = EXAMPLES[0]
    out = tmp_path / "big.usda"
    budget = 20_000_000  # enough for the skeletons, not for the baked points
    assert cli_main(["compile", str(src), "-o", str(tmp_path / "fine.usda"), "--memory-budget", str(budget)]) == 0
    assert cli_main(["compile", str(src), "--bake", "-o", str(out), "--memory-budget", str(budget)]) == 1
    err = capsys.readouterr().err
    assert "error[E052]" in err and "--bake" in err and "memory budget" in err, err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fine.usda"], "nothing half-written"


# ------------------------------------------------------------------------------------------------
# The self-check: point and curve array sizes
# ------------------------------------------------------------------------------------------------

def _damaged(tmp_path: Path, good: Path, edit: Callable[[Sdf.Layer], None]) -> Path:
    bad = tmp_path / f"bad{good.suffix}"
    layer = Sdf.Layer.CreateNew(str(bad))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(good)))
    edit(layer)
    assert layer.Save()
    return bad


@pytest.mark.parametrize("prim,attr", [("Cloud", "points"), ("Cloud", "normals"), ("Cloud", "primvars:displayColor"),
                                       ("Cloud", "widths"), ("Cloud", JOINT_PRIMVAR), ("Sticks", "points"),
                                       ("Sticks", "curveVertexCounts")])
def test_selfcheck_catches_a_wrong_sized_geometry_array(tmp_path: Path, prim: str, attr: str) -> None:
    from marionette_lang.usd.selfcheck import SelfCheckError, check_layer
    from marionette_lang.usd.writer import scene_arrays, write_scene

    scene = compile_scene(EXAMPLES[0])
    good = tmp_path / "good.usda"
    write_scene(scene, good)
    arrays = scene_arrays(scene)
    check_layer(good, scene, arrays)
    stage = Usd.Stage.Open(str(good))
    child = children(stage, f"/{scene.name}/{scene.figures[0].name}", prim)[0]
    path = child.GetPath().AppendProperty(attr)

    def shorten(layer: Sdf.Layer) -> None:
        spec = layer.GetAttributeAtPath(path)
        spec.default = type(spec.default)(list(spec.default)[:-1])

    with pytest.raises(SelfCheckError, match=prim):
        check_layer(_damaged(tmp_path, good, shorten), scene, arrays)


def test_selfcheck_catches_transform_and_baked_sample_errors(tmp_path: Path) -> None:
    from marionette_lang.usd.selfcheck import SelfCheckError, check_layer
    from marionette_lang.usd.writer import scene_arrays, write_scene

    scene = compile_scene(EXAMPLES[0])
    good, moved = tmp_path / "good.usdc", tmp_path / "moved.usdc"
    write_scene(scene, good, bake=True)
    write_scene(scene, moved)
    arrays = scene_arrays(scene)
    check_layer(good, scene, arrays, bake=True)
    check_layer(moved, scene, arrays)
    stage = Usd.Stage.Open(str(good))
    cloud = str(stage.GetPrimAtPath(f"/{scene.name}/{scene.figures[0].name}/Cloud").GetChildren()[0].GetPath())
    frame = float(scene.start + scene.frame_count // 2)

    def short_sample(layer: Sdf.Layer) -> None:
        value = layer.QueryTimeSample(Sdf.Path(f"{cloud}.points"), frame)
        layer.SetTimeSample(Sdf.Path(f"{cloud}.points"), frame, type(value)(list(value)[:-1]))

    with pytest.raises(SelfCheckError, match=f"points at {frame}"):
        check_layer(_damaged(tmp_path, good, short_sample), scene, arrays, bake=True)

    def missing_sample(layer: Sdf.Layer) -> None:
        layer.EraseTimeSample(Sdf.Path(f"{cloud}.normals"), float(scene.end))

    with pytest.raises(SelfCheckError, match="time samples"):
        check_layer(_damaged(tmp_path, good, missing_sample), scene, arrays, bake=True)

    moved_stage = Usd.Stage.Open(str(moved))
    turning = next(str(x.GetPath()) for x in Usd.PrimRange(moved_stage.GetPrimAtPath(Sdf.Path(cloud).GetParentPath()))
                   if x.IsA(UsdGeom.Xform) and x.GetAttribute("xformOp:orient").GetNumTimeSamples())

    def missing_orient(layer: Sdf.Layer) -> None:
        layer.EraseTimeSample(Sdf.Path(f"{turning}.xformOp:orient"), float(scene.end))

    with pytest.raises(SelfCheckError, match=r"xformOp:orient: samples from .* to the last"):
        check_layer(_damaged(tmp_path, moved, missing_orient), scene, arrays)

    def orient_twice(layer: Sdf.Layer) -> None:
        layer.GetAttributeAtPath(Sdf.Path(f"{turning}.xformOp:orient")).default = Gf.Quatd(1)

    with pytest.raises(SelfCheckError, match=r"xformOp:orient: needs either a default or time samples, not both"):
        check_layer(_damaged(tmp_path, moved, orient_twice), scene, arrays)

    def dropped_child(layer: Sdf.Layer) -> None:
        points = Sdf.Path(turning).AppendChild(Sdf.Path(turning).name)
        del layer.GetPrimAtPath(Sdf.Path(turning)).nameChildren[points.name]

    with pytest.raises(SelfCheckError, match="points in its children"):
        check_layer(_damaged(tmp_path, moved, dropped_child), scene, arrays)
    with pytest.raises(SelfCheckError, match=r"a Xform, expected Points \(baked\)"):
        check_layer(moved, scene, arrays, bake=True)
    with pytest.raises(SelfCheckError, match="expected an Xform, or the joint's own Points"):
        check_layer(good, scene, arrays)


# ------------------------------------------------------------------------------------------------
# The cloud: deterministic for a seed, volume shares, colours, normals; the sticks' styles
# ------------------------------------------------------------------------------------------------

STYLED = """use std.human
scene s {{
  frames 0..2
  style cloud {{ points {points} seed {seed} bones 30% flesh "#7a4b3a" bone "#f2f2f2" }}
  figure a : human {{ }}
  figure b : human {{ style stick {{ handless footless }} }}
  figure c : human {{ style stick {{ handless }} }}
}}
"""


def _styled(tmp_path: Path, name: str, points: int = 6000, seed: int = 7) -> Path:
    folder = tmp_path / name
    folder.mkdir()
    src = folder / "s.mar"
    src.write_text(STYLED.format(points=points, seed=seed), encoding="utf-8")
    out = folder / "s.usda"
    assert cli_main(["compile", str(src), "-o", str(out)]) == 0
    return out


def _cloud(path: Path, figure: str, attr: str = "points") -> np.ndarray:
    """An attribute of the figure's cloud children, one after the other, in the runtime's order
    (points as authored: in their Points' joint's frame)."""
    stage = Usd.Stage.Open(str(path))
    values = np.concatenate([vec3(c.GetAttribute(attr).Get()) for c in children(stage, f"/s/{figure}", "Cloud")])
    return values[runtime_order(stage, f"/s/{figure}")]


def test_cloud_is_deterministic_for_a_seed_and_differs_for_another(tmp_path: Path) -> None:
    """Two separate processes give byte-identical files; another seed moves every point."""
    src = tmp_path / "s.mar"
    src.write_text(STYLED.format(points=3000, seed=7), encoding="utf-8")
    outs = [tmp_path / f"run{n}.usda" for n in range(2)]
    for out in outs:
        run = subprocess.run([sys.executable, "-m", "marionette_lang", "compile", str(src), "-o", str(out)],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr
    assert outs[0].read_bytes() == outs[1].read_bytes()
    other = _styled(tmp_path, "seed8", points=3000, seed=8)
    a, b = _cloud(outs[0], "a"), _cloud(other, "a")
    assert a.shape == b.shape
    assert np.mean(np.all(np.isclose(a, b), axis=1)) < 0.01, "another seed gives another cloud"


def _ellipsoid_volumes(figure: Figure) -> np.ndarray:
    """Each segment's ellipsoid (thesis: reaching past the segment ends by half its radius), the
    root's as 0. Worked out here from the body, not taken from the sampler."""
    out = []
    for seg in figure.body.segments:
        half = seg.length / 2 + 0.5 * seg.radius
        out.append(0.0 if seg.parent < 0 else 4.0 / 3.0 * np.pi * half * seg.radius ** 2)
    return np.array(out)


def _segment_frames(path: Path, figure: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The cloud's points and normals in their own joints' frames, each point's joint, and the
    joint paths, from pxr alone: each point posed by pxr at the first frame, then brought back by
    the inverse of its joint's skeleton-space transform (UsdSkel's own), since a still subtree's
    points are authored in the frame of the joint it hangs from."""
    stage = Usd.Stage.Open(str(path))
    root = f"/s/{figure}"
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{root}/Skeleton"))
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    start = stage.GetStartTimeCode()
    query = UsdSkel.Cache().GetSkelQuery(skel)
    world = np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(start)))  # (J, 4, 4) row vectors
    owner = owners(stage, root, "Cloud")
    rot, at = world[owner, :3, :3], world[owner, 3, :3]
    points = np.einsum("nj,nij->ni", evaluated(stage, root, "Cloud", start) - at, rot)  # (p - t) R^T, row vectors
    normals = np.einsum("nj,nij->ni", evaluated(stage, root, "Cloud", start, "normals"), rot)
    return points, normals, owner, joints


@pytest.fixture(scope="module")
def styled(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Scene]:
    out = _styled(tmp_path_factory.mktemp("styled"), "styled")
    return out, compile_scene(out.with_suffix(".mar"))


def test_points_per_segment_in_proportion_to_ellipsoid_volume(styled: tuple[Path, Scene]) -> None:
    path, scene = styled
    figure = scene.figures[0]
    _, _, owner, joints = _segment_frames(path, "a")
    names = [j.rsplit("/", 1)[-1] for j in joints]
    counts = np.array([np.count_nonzero(owner == names.index(s.name)) for s in figure.body.segments])
    volumes = _ellipsoid_volumes(figure)
    share = volumes / volumes.sum() * figure.styles.cloud.points
    assert counts.sum() == figure.styles.cloud.points
    assert np.all(np.abs(counts - share) < 1.0), list(zip(names, counts, share.round(1), strict=False))
    assert counts[0] == 0, "the root has no ellipsoid"
    assert set(joints[j].rsplit("/", 1)[-1] for j in np.unique(owner)) <= {s.name for s in figure.body.segments}


def test_points_lie_in_their_ellipsoids(styled: tuple[Path, Scene]) -> None:
    path, scene = styled
    local, _, owner, joints = _segment_frames(path, "a")
    segs = {s.name: s for s in scene.figures[0].body.segments}
    for j in np.unique(owner):
        seg = segs[joints[j].rsplit("/", 1)[-1]]
        p = local[owner == j]
        half = seg.length / 2 + 0.5 * seg.radius
        q = (p[:, 0] ** 2 + p[:, 1] ** 2) / seg.radius ** 2 + (p[:, 2] - seg.length / 2) ** 2 / half ** 2
        assert np.all(q <= 1 + 1e-4), seg.name
        # The ellipsoid reaches past both ends of the segment.
        assert p[:, 2].min() < 0 and p[:, 2].max() > seg.length, seg.name


def test_colours_grade_from_bone_near_the_axis_to_flesh(styled: tuple[Path, Scene]) -> None:
    path, scene = styled
    style = scene.figures[0].styles.cloud
    bone, flesh = np.array(style.bone), np.array(style.flesh)
    local, _, owner, joints = _segment_frames(path, "a")
    segs = {s.name: s for s in scene.figures[0].body.segments}
    owned = [segs[joints[j].rsplit("/", 1)[-1]] for j in owner]
    radius = np.array([s.radius for s in owned])
    centre = np.array([s.length / 2 for s in owned])
    half = np.array([s.length / 2 + 0.5 * s.radius for s in owned])
    # The ellipsoid's radius at each point's height along the axis.
    reach = radius * np.sqrt(np.clip(1 - ((local[:, 2] - centre) / half) ** 2, 0, 1))
    colors = _cloud(path, "a", "primvars:displayColor")
    mix = np.hypot(local[:, 0], local[:, 1]) / reach  # 0 on the axis, 1 on the ellipsoid
    assert np.all((mix >= 0) & (mix <= 1 + 1e-5))
    want = (1 - mix)[:, None] * bone + mix[:, None] * flesh
    assert np.abs(colors - want).max() < 1e-4
    # Light near the axis, dark outside: the bones show through.
    lum = colors @ [0.2126, 0.7152, 0.0722]
    assert lum[mix < 0.1].mean() > lum[mix > 0.9].mean() + 0.3
    # A `bones` share of the points lies close to the axis (radius within 18% of the local reach),
    # more than the flesh alone would put there.
    assert np.mean(mix < 0.18) > 0.3


def test_normals_are_unit_and_point_outward(styled: tuple[Path, Scene]) -> None:
    path, scene = styled
    local, normals, owner, joints = _segment_frames(path, "a")
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
    segs = {s.name: s for s in scene.figures[0].body.segments}
    centre = np.array([[0.0, 0.0, segs[joints[j].rsplit("/", 1)[-1]].length / 2] for j in owner])
    outward = np.sum(normals * (local - centre), axis=1)
    assert np.all(outward >= -1e-6), "a normal points into its ellipsoid"
    # The surface normal of the ellipsoid: parallel to (x/r^2, y/r^2, (z-c)/h^2).
    r = np.array([segs[joints[j].rsplit("/", 1)[-1]].radius for j in owner])
    h = np.array([segs[joints[j].rsplit("/", 1)[-1]].length / 2 for j in owner]) + 0.5 * r
    grad = np.stack([local[:, 0] / r**2, local[:, 1] / r**2, (local[:, 2] - centre[:, 2]) / h**2], axis=1)
    grad /= np.linalg.norm(grad, axis=1, keepdims=True)
    assert np.abs(grad - normals).max() < 1e-3


def test_handless_footless_drop_the_hand_and_foot_sticks(styled: tuple[Path, Scene]) -> None:
    path, scene = styled
    stage = Usd.Stage.Open(str(path))
    drawn: dict[str, set[str]] = {}
    for figure in scene.figures:
        joints = [str(j).rsplit("/", 1)[-1] for j in
                  UsdSkel.Skeleton(stage.GetPrimAtPath(f"/s/{figure.name}/Skeleton")).GetJointsAttr().Get()]
        starts = stick_joints(stage, f"/s/{figure.name}")
        drawn[figure.name] = {joints[j] for j in starts}
        assert len(starts) == len(drawn[figure.name])
    body = scene.figures[0].body
    hands = {s.name for s in body.segments if s.name.endswith("hand")}
    feet = {s.name for s in body.segments if s.name.endswith("foot")}
    assert len(hands) == 2 and len(feet) == 2, "std.human has two hands and two feet"
    assert drawn["a"] == {s.name for s in body.segments if s.length > 0}, "every segment with a length"
    assert drawn["b"] == drawn["a"] - hands - feet
    assert drawn["c"] == drawn["a"] - hands


def test_examples_keep_small_clouds(example: Example) -> None:
    """The examples say `style cloud { points ... }`, so these tests stay fast."""
    for rt in example.figures.values():
        assert 0 < rt.figure.styles.cloud.points <= 5000


EMPTY = """class stub {
  segment a parent root length 0cm radius 0cm
}
class rod {
  segment a parent root length 50cm radius 0cm
}
scene e {
  frames 0..3
  figure f : stub { style cloud { points 0 } }
  figure g : stub { style cloud { points 10 } }
  figure h : rod { }
}
"""


@pytest.mark.parametrize("bake", [False, True])
def test_figures_with_nothing_to_draw(tmp_path: Path, bake: bool) -> None:
    """No volume (so no cloud, whatever `points` says) and no length (so no sticks): a `Cloud`
    with no children, an empty `Sticks`, and a valid file."""
    src = tmp_path / "e.mar"
    src.write_text(EMPTY, encoding="utf-8")
    out = tmp_path / "e.usda"
    assert cli_main(["compile", str(src), "-o", str(out), *(["--bake"] if bake else [])]) == 0
    errors, warnings = _validation_report(out)
    assert not errors and not warnings, errors + warnings
    stage = Usd.Stage.Open(str(out))
    for name, clouds, sticks in (("f", 0, 0), ("g", 0, 0), ("h", 0, 1)):
        assert len(children(stage, f"/e/{name}", "Cloud")) == clouds
        curves = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"/e/{name}/Sticks"))
        assert len(curves.GetCurveVertexCountsAttr().Get()) == sticks
        assert len(curves.GetPointsAttr().Get(1.0)) == 2 * sticks
        if not sticks:  # UsdGeom's empty extent
            want = UsdGeom.PointBased.ComputeExtent(curves.GetPointsAttr().Get())
            assert np.array_equal(np.array(curves.GetExtentAttr().Get(1.0)), np.array(want))


def _deep_chain(depth: int) -> str:
    segs = "".join(f"  segment s{i} parent {f's{i - 1}' if i else 'root'} length 2cm radius 5mm\n"
                   for i in range(depth))
    return ("marionette 1\nclass chain {\n" + segs + "}\n"
            "pose bend for chain {\n  s3 y 20deg\n  s31 x 15deg\n  s32 y -10deg\n  s40 z 30deg\n  s66 y 25deg\n}\n"
            "script curl for chain {\n  fps 30\n  key rest then 3\n  key bend then 2\n  key bend\n}\n"
            "scene s {\n  frames 0..8\n  style cloud { points 700 seed 3 }\n"
            "  figure c : chain { play curl from 0 }\n}\n")


def test_a_deep_chain_restarts_its_nesting_and_still_poses_as_the_runtime(tmp_path: Path) -> None:
    """Past NEST_DEPTH levels a joint's Xform starts again under `Cloud` with its skeleton-space
    transform (so `.usda` indentation stays bounded); pxr still poses every point as the runtime."""
    from marionette_lang.usd.geometry import NEST_DEPTH

    src, out = tmp_path / "deep.mar", tmp_path / "deep.usda"
    src.write_text(_deep_chain(2 * NEST_DEPTH + 6), encoding="utf-8")
    assert cli_main(["compile", str(src), "-o", str(out)]) == 0
    scene = compile_scene(src)
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    rt = runtime(scene.figures[0], frames)
    stage = Usd.Stage.Open(str(out))
    tops = [p.GetName() for p in stage.GetPrimAtPath("/s/c/Cloud").GetChildren()]
    assert len(tops) == 3 and tops[0] == "root", tops  # the root, and a restart every NEST_DEPTH levels
    deepest = max(p.GetPath().pathElementCount for p in Usd.PrimRange(stage.GetPrimAtPath("/s/c/Cloud")))
    assert deepest <= 3 + NEST_DEPTH + 1
    restarted = stage.GetPrimAtPath(f"/s/c/Cloud/{tops[1]}")
    assert UsdGeom.Xformable(restarted).GetOrderedXformOps()[0].GetTimeSamples(), "moves in skeleton space"
    for i, frame in enumerate(frames):
        err = np.abs(evaluated(stage, "/s/c", "Cloud", frame) - rt.points("Cloud", i)).max()
        assert err < TOL, f"frame {frame}: pxr and runtime differ by {err:.2e} m"


def _anchor_paths(stage: Usd.Stage, figure: str) -> dict[str, str]:
    """Each joint path -> the joint path whose Points holds its points, worked out from the
    Skeleton's animation as pxr reads it: a joint whose local transform changes over the frames,
    or with such a joint below it, holds its own; any other rides with its parent's."""
    anim = UsdSkel.Animation(stage.GetPrimAtPath(f"{figure}/Skeleton/Motion"))
    joints = [str(j) for j in anim.GetJointsAttr().Get()]
    times = anim.GetRotationsAttr().GetTimeSamples()
    rot = np.array([np.array(anim.GetRotationsAttr().Get(t), dtype=np.float64) for t in times])
    at = np.array([np.array(anim.GetTranslationsAttr().Get(t), dtype=np.float64) for t in times])
    moves = {j for k, j in enumerate(joints) if "/" not in j or np.ptp(rot[:, k], axis=0).max() > 1e-7
             or np.ptp(at[:, k], axis=0).max() > 0}
    moving = {p for j in moves for p in ["/".join(j.split("/")[:n]) for n in range(1, j.count("/") + 2)]}
    return {j: j if j in moving else next(a for a in ("/".join(j.split("/")[:n]) for n in range(j.count("/"), 0, -1))
                                          if a in moving) for j in joints}


def test_a_still_subtree_rides_in_the_points_of_the_joint_it_hangs_from(example: Example) -> None:
    """The cloud has a Points per rigid part: every point's joint (its `primvars:marionette:joint`)
    is its Points' own joint or one that never moves against it, as the animation says."""
    stage = Usd.Stage.Open(str(example.skinned))
    for name in example.figures:
        figure = f"/{example.scene.name}/{name}"
        anchors = _anchor_paths(stage, figure)
        joints = list(anchors)
        held = 0
        for part in children(stage, figure, "Cloud"):
            own = str(part.GetParent().GetPath()).split("/Cloud/", 1)[1]
            riding = {joints[j] for j in np.unique(np.array(part.GetAttribute(JOINT_PRIMVAR).Get()))}
            assert {anchors[j] for j in riding} == {j for j in joints if j.endswith("/" + part.GetName())
                                                    or j == part.GetName()}, (part.GetPath(), own, riding)
            held += len(riding - {anchors[j] for j in riding})
        if name in ("wendy", "sam"):
            assert held > 0, "walk.mar holds still hands and feet in their forearms' and legs' Points"


FLAT = """class flat {{
{segments}}}
pose turned for flat {{ s3 y 40deg }}
script turn for flat {{
  fps 30
  key rest then 3
  key turned
}}
scene s {{
  frames 0..3
  style cloud {{ points 400 seed 2 }}
  figure w : flat {{ {play} }}
}}
"""


@pytest.mark.parametrize("play", ["", "play turn from 0"])
def test_a_still_figure_is_one_points_and_a_turning_segment_its_own(tmp_path: Path, play: str) -> None:
    """Nothing moves: the whole cloud is the root's one Points (in the root's frame). One segment
    turns: it gets its own Xform and Points, the rest stay with the root; pxr poses both as the runtime."""
    src, out = tmp_path / "flat.mar", tmp_path / "flat.usda"
    segments = "".join(f"  segment s{i} parent root length 10cm radius 2cm\n" for i in range(8))
    src.write_text(FLAT.format(segments=segments, play=play), encoding="utf-8")
    assert cli_main(["compile", str(src), "-o", str(out)]) == 0
    stage = Usd.Stage.Open(str(out))
    parts = [str(p.GetPath()) for p in children(stage, "/s/w", "Cloud")]
    assert parts == ["/s/w/Cloud/root/root", *(["/s/w/Cloud/root/s3/s3"] if play else [])]
    scene = compile_scene(src)
    rt = runtime(scene.figures[0], np.arange(scene.start, scene.end + 1, dtype=np.float64))
    assert np.array_equal(owners(stage, "/s/w", "Cloud"), rt.local["Cloud"][1])
    for i, frame in enumerate(range(scene.start, scene.end + 1)):
        assert np.abs(evaluated(stage, "/s/w", "Cloud", frame) - rt.points("Cloud", i)).max() < TOL
