"""The `Cloud` and `Sticks` prims: pxr's skinning of them against our runtime, and `--bake`.

Every example is compiled through the command line (skinned, and with `--bake`) and read back
with pxr. The acceptance line of issue 3: UsdSkel's own skinning (the skinning query, and
`UsdSkel.BakeSkinning`) of both prims equals the runtime's posed points
(`runtime.skinning.pose_points` with `runtime.evaluate`'s transforms) within 1e-5 m at every
frame. The cloud's properties (determinism, volume shares, colours, normals) are checked on the
file, against numbers this file works out from the body itself.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdValidation

from marionette_lang.cli import main as cli_main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Scene
from marionette_lang.runtime.evaluate import Posed, figure_cloud, figure_sticks, pose_figure
from marionette_lang.runtime.skinning import pose_points, pose_vectors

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


# ------------------------------------------------------------------------------------------------
# The acceptance line: pxr's skinning equals our runtime's posed points at every frame
# ------------------------------------------------------------------------------------------------

def test_skinning_query_equals_runtime_at_every_frame(example: Example) -> None:
    stage = Usd.Stage.Open(str(example.skinned))
    cache = UsdSkel.Cache()
    checked = 0
    for name, rt in example.figures.items():
        root = UsdSkel.Root(stage.GetPrimAtPath(f"/{example.scene.name}/{name}"))
        assert root, "the figure is a SkelRoot"
        cache.Populate(root, Usd.PrimDefaultPredicate)
        bindings = cache.ComputeSkelBindings(root, Usd.PrimDefaultPredicate)
        assert len(bindings) == 1
        binding = bindings[0]
        assert binding.GetSkeleton().GetPrim().GetPath() == Sdf.Path(f"/{example.scene.name}/{name}/Skeleton")
        skel_query = cache.GetSkelQuery(binding.GetSkeleton())
        targets = {q.GetPrim().GetName(): q for q in binding.GetSkinningTargets()}
        assert sorted(targets) == sorted(PRIMS), "both prims are skinned by this skeleton"
        for prim_name, query in targets.items():
            assert query.HasJointInfluences() and query.GetNumInfluencesPerComponent() == 1
            assert query.GetInterpolation() == UsdGeom.Tokens.vertex
            assert query.GetGeomBindTransform() == Gf.Matrix4d(1.0)
            rest = UsdGeom.PointBased(query.GetPrim()).GetPointsAttr().Get()
            assert len(rest) == len(rt.local[prim_name][0]) > 0
            for i, frame in enumerate(example.frames):
                xforms = skel_query.ComputeSkinningTransforms(frame)
                points = type(rest)(rest)
                assert query.ComputeSkinnedPoints(xforms, points, frame)
                err = np.abs(vec3(points) - rt.points(prim_name, i)).max()
                assert err < TOL, f"{name}/{prim_name} frame {frame}: pxr and runtime differ by {err:.2e} m"
                checked += 1
    assert checked == len(example.figures) * len(PRIMS) * len(example.frames)


def test_bake_skinning_equals_runtime_at_every_frame(example: Example, tmp_path: Path) -> None:
    """`UsdSkel.BakeSkinning` on a copy: points, and the cloud's normals too."""
    copy = tmp_path / example.skinned.name
    shutil.copy(example.skinned, copy)
    stage = Usd.Stage.Open(str(copy))
    assert UsdSkel.BakeSkinning(stage.Traverse())
    frames = example.frames.tolist()
    for name, rt in example.figures.items():
        for prim_name in PRIMS:
            attr = UsdGeom.PointBased(stage.GetPrimAtPath(prim_path(example, name, prim_name))).GetPointsAttr()
            assert attr.GetTimeSamples() == frames or len(frames) == 1
            for i, frame in enumerate(frames):
                err = np.abs(vec3(attr.Get(frame)) - rt.points(prim_name, i)).max()
                assert err < TOL, f"{name}/{prim_name} frame {frame}: {err:.2e} m"
        normals = UsdGeom.PointBased(stage.GetPrimAtPath(prim_path(example, name, "Cloud"))).GetNormalsAttr()
        owner = rt.local["Cloud"][1]
        for i, frame in enumerate(frames):
            want = pose_vectors(rt.normals, owner, rt.posed.transforms[i])
            assert np.abs(vec3(normals.Get(frame)) - want).max() < TOL, f"{name} normals at frame {frame}"


# ------------------------------------------------------------------------------------------------
# The prims: types, binding, array sizes, extents
# ------------------------------------------------------------------------------------------------

def test_prims_and_binding(example: Example) -> None:
    stage = Usd.Stage.Open(str(example.skinned))
    for name, rt in example.figures.items():
        root = stage.GetPrimAtPath(f"/{example.scene.name}/{name}")
        assert [c.GetName() for c in root.GetChildren()] == ["Skeleton", *PRIMS]
        skeleton = f"/{example.scene.name}/{name}/Skeleton"
        cloud = UsdGeom.Points(root.GetChild("Cloud"))
        sticks = UsdGeom.BasisCurves(root.GetChild("Sticks"))
        assert cloud and sticks
        assert sticks.GetTypeAttr().Get() == UsdGeom.Tokens.linear
        count = len(rt.local["Sticks"][0]) // 2
        assert list(sticks.GetCurveVertexCountsAttr().Get()) == [2] * count
        n = len(rt.local["Cloud"][0])
        assert n == rt.figure.styles.cloud.points
        assert len(cloud.GetPointsAttr().Get()) == n
        assert len(cloud.GetNormalsAttr().Get()) == n
        assert cloud.GetNormalsInterpolation() == UsdGeom.Tokens.vertex
        color = UsdGeom.PrimvarsAPI(cloud).GetPrimvar("displayColor")
        assert color.GetInterpolation() == UsdGeom.Tokens.vertex and len(color.Get()) == n
        assert cloud.GetWidthsInterpolation() == UsdGeom.Tokens.vertex and len(cloud.GetWidthsAttr().Get()) == n
        assert min(cloud.GetWidthsAttr().Get()) > 0
        assert sticks.GetWidthsInterpolation() == UsdGeom.Tokens.constant and sticks.GetWidthsAttr().Get()[0] > 0
        for prim, want in ((cloud, n), (sticks, 2 * count)):
            p = prim.GetPrim()
            assert p.HasAPI(UsdSkel.BindingAPI)
            binding = UsdSkel.BindingAPI(p)
            assert binding.GetSkeletonRel().GetTargets() == [Sdf.Path(skeleton)]
            indices, weights = binding.GetJointIndicesPrimvar(), binding.GetJointWeightsPrimvar()
            assert indices.GetElementSize() == 1 and weights.GetElementSize() == 1
            assert indices.GetInterpolation() == weights.GetInterpolation() == UsdGeom.Tokens.vertex
            assert len(indices.Get()) == len(weights.Get()) == want
            assert np.all(np.array(weights.Get()) == 1.0)
            assert list(indices.Get()) == rt.local[prim.GetPrim().GetName()][1].tolist()
            assert binding.GetGeomBindTransformAttr().Get() == Gf.Matrix4d(1.0)
            # The authored extent bounds the bind-pose points, as UsdGeom computes it.
            points, widths = prim.GetPointsAttr().Get(), prim.GetWidthsAttr().Get()
            computed = (UsdGeom.Points if prim is cloud else UsdGeom.Curves).ComputeExtent(points, widths)
            assert computed is not None
            assert np.allclose(np.array(prim.GetExtentAttr().Get()), np.array(computed), atol=1e-6)
            plugin = UsdGeom.Boundable.ComputeExtentFromPlugins(UsdGeom.Boundable(p), Usd.TimeCode.Default())
            assert np.allclose(np.array(prim.GetExtentAttr().Get()), np.array(plugin), atol=1e-6)


def test_sticks_run_from_joint_to_distal_end(example: Example) -> None:
    """Each stick starts at its segment's joint and ends where a child joint (or the end joint)
    sits, in the bind pose: read from the Skeleton's bindTransforms, not from the runtime."""
    stage = Usd.Stage.Open(str(example.skinned))
    for name in example.figures:
        skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/{example.scene.name}/{name}/Skeleton"))
        joints = [str(j) for j in skel.GetJointsAttr().Get()]
        bind = np.array(skel.GetBindTransformsAttr().Get())  # row-vector matrices: translation in row 3
        where = bind[:, 3, :3]
        sticks = UsdGeom.BasisCurves(stage.GetPrimAtPath(prim_path(example, name, "Sticks")))
        ends = vec3(sticks.GetPointsAttr().Get()).reshape(-1, 2, 3)
        owner = np.array(UsdSkel.BindingAPI(sticks.GetPrim()).GetJointIndicesPrimvar().Get()).reshape(-1, 2)
        assert np.all(owner[:, 0] == owner[:, 1])
        for (a, b), j in zip(ends, owner[:, 0], strict=True):
            assert np.allclose(a, where[j], atol=1e-6), joints[j]
            children = [k for k, p in enumerate(joints) if p.rsplit("/", 1)[0] == joints[j]]
            assert any(np.allclose(b, where[k], atol=1e-6) for k in children), f"{joints[j]}: end is off"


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
    """A control: skel primvars left on a prim without SkelBindingAPI (a half-removed binding)
    are reported, so the clean reports above mean something."""
    layer = Sdf.Layer.CreateNew(str(tmp_path / "damaged.usda"))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(example.skinned)))
    figure = example.scene.figures[0].name
    layer.GetPrimAtPath(prim_path(example, figure, "Cloud")).ClearInfo("apiSchemas")
    assert layer.Save()
    errors, _ = _validation_report(tmp_path / "damaged.usda")
    assert any("SkelBindingAPI" in e for e in errors), errors


@pytest.mark.parametrize("which", ["baked", "baked_crate"])
def test_bake_writes_runtime_points_every_frame_and_no_binding(example: Example, which: str) -> None:
    stage = Usd.Stage.Open(str(getattr(example, which)))
    frames = example.frames.tolist()
    for name, rt in example.figures.items():
        root = stage.GetPrimAtPath(f"/{example.scene.name}/{name}")
        assert root.GetTypeName() == "SkelRoot", "the skeleton and its animation stay"
        assert UsdSkel.Skeleton(root.GetChild("Skeleton"))
        for prim_name in PRIMS:
            prim = root.GetChild(prim_name)
            assert not prim.HasAPI(UsdSkel.BindingAPI)
            assert prim.GetAppliedSchemas() == []
            props = [p.GetName() for p in prim.GetAuthoredProperties()]
            assert not [p for p in props if p.startswith(("skel:", "primvars:skel:"))], props
            geom = UsdGeom.PointBased(prim)
            assert geom.GetPointsAttr().GetTimeSamples() == frames
            assert geom.GetExtentAttr().GetTimeSamples() == frames
            for i, frame in enumerate(frames):
                points = vec3(geom.GetPointsAttr().Get(frame))
                assert np.abs(points - rt.points(prim_name, i)).max() < TOL, f"{name}/{prim_name} {frame}"
                box = np.array(geom.GetExtentAttr().Get(frame))
                assert np.all(box[0] <= points.min(axis=0)) and np.all(box[1] >= points.max(axis=0))
        normals = UsdGeom.PointBased(root.GetChild("Cloud")).GetNormalsAttr()
        assert normals.GetTimeSamples() == frames
        for i, frame in enumerate(frames):
            want = pose_vectors(rt.normals, rt.local["Cloud"][1], rt.posed.transforms[i])
            assert np.abs(vec3(normals.Get(frame)) - want).max() < TOL
        # No UsdSkel consumer skins these prims any more: nothing is bound.
        cache = UsdSkel.Cache()
        cache.Populate(UsdSkel.Root(root), Usd.PrimDefaultPredicate)
        targets = [q for b in cache.ComputeSkelBindings(UsdSkel.Root(root), Usd.PrimDefaultPredicate)
                   for q in b.GetSkinningTargets()]
        assert targets == []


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
                                       ("Cloud", "primvars:skel:jointIndices"), ("Sticks", "points"),
                                       ("Sticks", "primvars:skel:jointWeights"), ("Sticks", "curveVertexCounts")])
def test_selfcheck_catches_a_wrong_sized_geometry_array(tmp_path: Path, prim: str, attr: str) -> None:
    from marionette_lang.usd.selfcheck import SelfCheckError, check_layer
    from marionette_lang.usd.writer import scene_arrays, write_scene

    scene = compile_scene(EXAMPLES[0])
    good = tmp_path / "good.usda"
    write_scene(scene, good)
    arrays = scene_arrays(scene)
    check_layer(good, scene, arrays)
    path = Sdf.Path(f"/{scene.name}/{scene.figures[0].name}/{prim}.{attr}")

    def shorten(layer: Sdf.Layer) -> None:
        spec = layer.GetAttributeAtPath(path)
        spec.default = type(spec.default)(list(spec.default)[:-1])

    with pytest.raises(SelfCheckError, match=prim):
        check_layer(_damaged(tmp_path, good, shorten), scene, arrays)


def test_selfcheck_catches_baked_sample_errors_and_a_leftover_binding(tmp_path: Path) -> None:
    from marionette_lang.usd.selfcheck import SelfCheckError, check_layer
    from marionette_lang.usd.writer import scene_arrays, write_scene

    scene = compile_scene(EXAMPLES[0])
    good, skinned = tmp_path / "good.usdc", tmp_path / "skinned.usdc"
    write_scene(scene, good, bake=True)
    write_scene(scene, skinned)
    arrays = scene_arrays(scene)
    check_layer(good, scene, arrays, bake=True)
    cloud = f"/{scene.name}/{scene.figures[0].name}/Cloud"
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
    with pytest.raises(SelfCheckError, match="still bound"):
        check_layer(skinned, scene, arrays, bake=True)
    with pytest.raises(SelfCheckError, match="not bound"):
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


def _cloud_points(path: Path, figure: str) -> np.ndarray:
    stage = Usd.Stage.Open(str(path))
    return vec3(UsdGeom.Points(stage.GetPrimAtPath(f"/s/{figure}/Cloud")).GetPointsAttr().Get())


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
    a, b = _cloud_points(outs[0], "a"), _cloud_points(other, "a")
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
    """The cloud's points and normals taken back into their joints' frames via the file's
    bindTransforms, each point's joint, and the joint paths."""
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/s/{figure}/Skeleton"))
    joints = [str(j) for j in skel.GetJointsAttr().Get()]
    bind = np.array(skel.GetBindTransformsAttr().Get()).transpose(0, 2, 1)  # column-vector form
    cloud = UsdGeom.Points(stage.GetPrimAtPath(f"/s/{figure}/Cloud"))
    owner = np.array(UsdSkel.BindingAPI(cloud.GetPrim()).GetJointIndicesPrimvar().Get())
    inv = np.linalg.inv(bind)[owner]
    p = vec3(cloud.GetPointsAttr().Get())
    n = vec3(cloud.GetNormalsAttr().Get())
    local = np.einsum("nij,nj->ni", inv[:, :3, :3], p) + inv[:, :3, 3]
    normals = np.einsum("nij,nj->ni", inv[:, :3, :3], n)
    return local, normals, owner, joints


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
    stage = Usd.Stage.Open(str(path))
    colors = vec3(UsdGeom.PrimvarsAPI(stage.GetPrimAtPath("/s/a/Cloud")).GetPrimvar("displayColor").Get())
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
        sticks = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"/s/{figure.name}/Sticks"))
        skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"/s/{figure.name}/Skeleton"))
        joints = [str(j).rsplit("/", 1)[-1] for j in skel.GetJointsAttr().Get()]
        owner = UsdSkel.BindingAPI(sticks.GetPrim()).GetJointIndicesPrimvar().Get()
        drawn[figure.name] = {joints[j] for j in owner}
        assert len(sticks.GetCurveVertexCountsAttr().Get()) == len(drawn[figure.name])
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
    """No volume (so no cloud, whatever `points` says) and no length (so no sticks): empty,
    valid prims with UsdGeom's empty extent."""
    src = tmp_path / "e.mar"
    src.write_text(EMPTY, encoding="utf-8")
    out = tmp_path / "e.usda"
    assert cli_main(["compile", str(src), "-o", str(out), *(["--bake"] if bake else [])]) == 0
    errors, warnings = _validation_report(out)
    assert not errors and not warnings, errors + warnings
    stage = Usd.Stage.Open(str(out))
    for name, clouds, sticks in (("f", 0, 0), ("g", 0, 0), ("h", 0, 1)):
        cloud = UsdGeom.Points(stage.GetPrimAtPath(f"/e/{name}/Cloud"))
        curves = UsdGeom.BasisCurves(stage.GetPrimAtPath(f"/e/{name}/Sticks"))
        assert len(cloud.GetPointsAttr().Get(1.0)) == clouds
        assert len(curves.GetCurveVertexCountsAttr().Get()) == sticks
        want = UsdGeom.PointBased.ComputeExtent(cloud.GetPointsAttr().Get())
        assert np.array_equal(np.array(cloud.GetExtentAttr().Get(1.0)), np.array(want))
