"""`marionette import usd` (docs/interchange.md, "USD to a class and a take"): through the real CLI.

What is measured is what plays: the `.mar` the import writes is compiled to USD, and its joints'
world positions (pxr's UsdSkel evaluation, times the prims' transforms) are compared with the
source's at every frame. Sources: a foreign skeleton built here with pxr (CMU's BVH take as a Y-up,
centimetre stage with CMU's joint names, under a moved Xform, beside a mesh), our own compiles, and
the round trip through Blender (compile, Blender import, Blender USD export, import usd, compile),
which tests/blender_roundtrip.py runs in `.venv-blender` (the `bpy` module, never with usd-core).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt
from test_bvh import CMU, CMU_ARGS
from test_usd_readback import SYNTHETIC

from marionette_lang.cli import main
from marionette_lang.core.take import load_take
from marionette_lang.interchange.bvh import parse_bvh
from marionette_lang.interchange.bvh_import import identifier
from marionette_lang.interchange.bvh_tree import positions, rotations

ROOT = Path(__file__).resolve().parents[1]
BLENDER_PY = ROOT / ".venv-blender" / "bin" / "python"
ROUND_TRIP = ROOT / "tests" / "blender_roundtrip.py"
ADDON = ROOT / "editors" / "blender" / "marionette_usd.py"
TOL = 1e-4  # metres: the acceptance line of the round trip (issue 15)
CM_PER_UNIT = 5.6444  # CMU's BVH unit (0.056444 m) in centimetres
Y_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # a Y-up point (x, y, z) is our (x, -z, y)


def world_joints(usd: Path, skeleton: str | None = None, last: int | None = None) -> dict[str, np.ndarray]:
    """Joint path -> (F, 3) world positions in metres, +Z up, at every time code of the stage's range (or
    from its start to `last`)."""
    stage = Usd.Stage.Open(str(usd))
    prims = [p for p in stage.Traverse()
             if p.IsA(UsdSkel.Skeleton) and (skeleton is None or skeleton in str(p.GetPath()))]
    assert len(prims) == 1, [str(p.GetPath()) for p in prims]
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(prims[0]))
    up = Y_UP if UsdGeom.GetStageUpAxis(stage) == "Y" else np.eye(3)
    metres = UsdGeom.GetStageMetersPerUnit(stage)
    cache, out = UsdGeom.XformCache(), []
    for t in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode() if last is None else last) + 1):
        cache.SetTime(t)
        world = np.array(query.ComputeJointSkelTransforms(t)) @ np.array(cache.GetLocalToWorldTransform(prims[0]))
        out.append(world[:, 3, :3] @ up.T * metres)
    at = np.stack(out)
    return {str(name): at[:, j] for j, name in enumerate(query.GetJointOrder())}


def leaf_names(joints: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """By each joint's own name (the last element of its path) made a NAME, as import usd names segments;
    a name two joints share is left out."""
    named = [(identifier(name.rsplit("/", 1)[-1], "joint"), v) for name, v in joints.items()]
    twice = {n for n, _ in named if sum(1 for m, _ in named if m == n) > 1}
    return {n: v for n, v in named if n not in twice}


def compile_usd(mar: Path) -> Path:
    out = mar.with_name(f"{mar.stem}.compiled.usda")  # never the stage the .mar came from
    assert main(["compile", str(mar), "-o", str(out)]) == 0
    return out


def import_usd(usd: Path, out: Path, *args: str) -> int:
    return main(["import", "usd", str(usd), "-o", str(out), *args])


# --- a foreign skeleton, built with pxr ----------------------------------------------------------------


def cmu_stage(path: Path, frames: int | None = None, placed: tuple[float, float, float] = (120.0, 0.0, -40.0)) -> None:
    """CMU's take as another tool would write it: Y up, centimetres, joints named as in the BVH (`Hips`,
    `LeftHip`, `lhand`), each End Site a leaf joint `end`, the SkelRoot under an Xform moved by `placed`
    (cm), beside a mesh. Rest pose: the BVH's offsets, unturned."""
    bvh = parse_bvh(CMU.read_bytes(), str(CMU))
    joints = bvh.joints
    count = len(bvh.motion) if frames is None else frames
    paths: list[str] = []
    for j in joints:
        paths.append(j.name if j.parent < 0 else f"{paths[j.parent]}/{j.name}")
    rows = [(i, f"{paths[i]}/end") for i, j in enumerate(joints) if j.end_site is not None]
    names = paths + [p for _, p in rows]
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    stage.SetTimeCodesPerSecond(round(1.0 / bvh.frame_time))
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(count - 1)
    UsdGeom.Xform.Define(stage, "/World").AddTranslateOp().Set(Gf.Vec3d(*placed))
    UsdSkel.Root.Define(stage, "/World/Actor")
    UsdGeom.Mesh.Define(stage, "/World/Actor/Body").CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    skel = UsdSkel.Skeleton.Define(stage, "/World/Actor/Skel")
    skel.CreateJointsAttr(names)
    offsets = [np.array(j.offset) for j in joints] + [np.array(joints[i].end_site) for i, _ in rows]
    rest = [Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(*(o * CM_PER_UNIT))) for o in offsets]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(rest))
    world = []
    parents = [j.parent for j in joints] + [i for i, _ in rows]
    for k, m in enumerate(rest):
        world.append(m * world[parents[k]] if parents[k] >= 0 else m)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray(world))
    anim = UsdSkel.Animation.Define(stage, "/World/Actor/Skel/Motion")
    anim.CreateJointsAttr(names)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    pos = [positions(bvh, i)[:count] * CM_PER_UNIT for i in range(len(joints))]
    turns = [rotations(j.channels, bvh.motion[:count, j.column: j.column + len(j.channels)]) for j in joints]
    ends = [np.array(joints[i].end_site) * CM_PER_UNIT for i, _ in rows]
    for f in range(count):
        t = [Gf.Vec3f(*p[f]) for p in pos] + [Gf.Vec3f(*e) for e in ends]
        q = [Gf.Quatf(Gf.Matrix4d(Gf.Matrix3d(*r[:, :, f].T.flatten()), Gf.Vec3d(0.0)).ExtractRotationQuat())
             for r in turns] + [Gf.Quatf(1.0)] * len(rows)
        anim.CreateTranslationsAttr().Set(Vt.Vec3fArray(t), f)
        anim.CreateRotationsAttr().Set(Vt.QuatfArray(q), f)
    anim.CreateScalesAttr().Set(Vt.Vec3hArray([Gf.Vec3h(1.0)] * len(names)))
    stage.GetRootLayer().Save()


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("foreign") / "cmu.usda"
    cmu_stage(path, frames=240)
    return path


def test_foreign_stage_plays_as_its_bvh(foreign: Path, tmp_path: Path) -> None:
    """Y up and centimetres come through: every joint of the compiled import is where the USD puts it, and
    where `import bvh` of the same take puts it (the same class: names, links and End Sites)."""
    assert import_usd(foreign, tmp_path / "cmu.mar") == 0
    text = (tmp_path / "cmu.mar").read_text()
    assert "+Y up turned to +Z up, 0.01 m per stage unit." in text
    assert "segment lefthip parent lhipjoint" in text and "# LeftHip" in text
    ours = leaf_names(world_joints(compile_usd(tmp_path / "cmu.mar")))
    theirs = leaf_names(world_joints(foreign))
    shared = set(ours) & set(theirs)
    assert len(shared) == 31, sorted(set(theirs) - shared)  # the BVH's 31 joints (its End Sites are `end`s)
    worst = max(float(np.abs(ours[n] - theirs[n]).max()) for n in shared)
    assert worst < 1e-5, worst
    assert main(["import", "bvh", str(CMU), "-o", str(tmp_path / "bvh.mar"), *CMU_ARGS]) == 0
    bvh = leaf_names(world_joints(compile_usd(tmp_path / "bvh.mar")))
    assert set(bvh) == set(ours)
    shift = Y_UP @ np.array([120.0, 0.0, -40.0]) * 0.01  # the Xform above the SkelRoot
    worst = max(float(np.abs(ours[n] - shift - bvh[n][:240]).max()) for n in bvh)
    assert worst < 1e-5, worst


def test_onto_std_human_as_import_bvh_onto(foreign: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`--onto std.human` retargets as `import bvh --onto` does: the same map, the same take."""
    lines = CMU.read_text().splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("Frames:"))
    short = tmp_path / "short.bvh"
    short.write_text("\n".join([*lines[:at], "Frames: 240", *lines[at + 1: at + 2 + 240]]) + "\n")
    assert main(["import", "bvh", str(short), "-o", str(tmp_path / "bvh.mar"), *CMU_ARGS, "--onto", "std.human",
                 "--species", "female_50"]) == 0
    assert import_usd(foreign, tmp_path / "usd.mar", "--onto", "std.human", "--species", "female_50") == 0
    said = capsys.readouterr()
    assert "map cmu" in said.out and "follow the USD" in said.out and "retargeted" in said.err
    a, b = load_take(tmp_path / "bvh.npz"), load_take(tmp_path / "usd.npz")
    assert a.names == b.names and a.angles.shape == b.angles.shape == (240, len(a.names), 3)
    assert np.abs(b.angles - a.angles).max() < 1e-3
    assert np.abs((b.root_at - a.root_at)[:, 2]).max() < 1e-3  # heights; the travel is scaled by leg length
    assert "use std.human" in (tmp_path / "usd.mar").read_text()
    assert main(["check", str(tmp_path / "usd.mar")]) == 0


def test_names_follow_the_rule(tmp_path: Path) -> None:
    """A joint's name is its path's last element, made a NAME by import bvh's rule; clashes get `_2`."""
    path = tmp_path / "names.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    skel = UsdSkel.Skeleton.Define(stage, "/Armature/Skeleton")
    hips = "Root/mixamorig_Hips"
    names = ["Root", hips, f"{hips}/Bone_001", f"{hips}/L", f"{hips}/L/Hand", f"{hips}/L/Hand/Tip", f"{hips}/R",
             f"{hips}/R/Hand", f"{hips}/R/Hand/Tip", f"{hips}/Hüfte"]
    skel.CreateJointsAttr(names)
    rest = [Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(0, k * 0.01, 0.1)) for k in range(len(names))]
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray(rest))
    stage.GetRootLayer().Save()
    assert import_usd(path, tmp_path / "names.mar") == 0
    text = (tmp_path / "names.mar").read_text()
    for seg in ("segment mixamorig_hips parent root", "segment bone_001 parent mixamorig_hips", "segment l ",
                "segment hand parent l", "segment hand_2 parent r", "segment hufte parent mixamorig_hips"):
        assert seg in text, (seg, text)
    assert "not animated: its rest pose" in text and "frames 0..0" in text
    assert main(["check", str(tmp_path / "names.mar")]) == 0


# --- our own compiles, and Blender's round trip ---------------------------------------------------------


def _synthetic(folder: Path) -> Path:
    for rel, text in SYNTHETIC.items():
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_text(text.lstrip(), encoding="utf-8")
    return folder / "lab.mar"


def _figures(usd: Path) -> list[str]:
    stage = Usd.Stage.Open(str(usd))
    return [str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]


def _round_trip_error(original: Path, skeleton_in_original: str, back_usd: Path) -> float:
    """The largest distance, over frames and joints, between a figure of the original compile and the
    compile of its import; every original joint must be there, by name."""
    ours = leaf_names(world_joints(original, skeleton_in_original))
    back = leaf_names(world_joints(back_usd))
    assert set(ours) <= set(back), sorted(set(ours) - set(back))
    frames = min(len(next(iter(ours.values()))), len(next(iter(back.values()))))
    assert frames == len(next(iter(ours.values())))
    return max(float(np.abs(ours[n] - back[n][:frames]).max()) for n in ours)


def test_our_own_compile_imports_back(tmp_path: Path) -> None:
    """No Blender: compile, import usd, compile; the synthetic scene's figures (placed, turned, a class
    with branches) keep every joint."""
    usd = compile_usd(_synthetic(tmp_path))
    for k, skel in enumerate(_figures(usd)):
        out = tmp_path / f"back{k}.mar"
        assert import_usd(usd, out, "--skeleton", skel) == 0
        assert _round_trip_error(usd, skel, compile_usd(out)) < 1e-6


@pytest.fixture(scope="module")
def blender_exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path, list[dict]]]:
    """walk.mar and the synthetic scene compiled, imported into Blender and exported back, one process."""
    assert BLENDER_PY.exists(), f"{BLENDER_PY} is missing: `make test` makes it (the pinned bpy, Makefile BPY)"
    folder = tmp_path_factory.mktemp("roundtrip")
    sources = {"walk": ROOT / "examples" / "walk.mar", "synthetic": _synthetic(folder)}
    files, compiled = [], {}
    for name, src in sources.items():
        usd = folder / f"{name}.usda"
        assert main(["compile", str(src), "-o", str(usd)]) == 0
        compiled[name] = usd
        files.append({"path": str(usd), "export": str(folder / f"{name}.blender.usda")})
    (folder / "request.json").write_text(json.dumps({"addon": str(ADDON), "files": files}), encoding="utf-8")
    proc = subprocess.run([str(BLENDER_PY), str(ROUND_TRIP), str(folder / "request.json"), str(folder / "out.json")],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    seen = json.loads((folder / "out.json").read_text(encoding="utf-8"))
    return {name: (compiled[name], Path(s["export"]), s) for name, s in zip(sources, seen, strict=True)}


@pytest.mark.parametrize("name", ["walk", "synthetic"])
def test_blender_round_trip(blender_exports: dict, name: str, tmp_path: Path) -> None:
    """Compile, Blender import, Blender USD export, import usd, compile: every joint of every figure within
    1e-4 m of the original at every frame (issue 15's acceptance)."""
    original, exported, seen = blender_exports[name]
    assert seen["export_result"] == ["FINISHED"], seen
    theirs = _figures(exported)
    assert len(theirs) == len(_figures(original)) > 0
    worst = {}
    for k, skel in enumerate(_figures(original)):
        figure = skel.split("/")[2]
        mine = [p for p in theirs if f"/{figure}/" in p]
        assert len(mine) == 1, (figure, theirs)
        out = tmp_path / f"{figure}.mar"
        assert import_usd(exported, out, "--skeleton", mine[0]) == 0
        worst[figure] = _round_trip_error(original, skel, compile_usd(out))
        del k
    print(f"\n{name}: round trip, largest joint error per figure (m):", {k: f"{v:.2e}" for k, v in worst.items()})
    assert max(worst.values()) < TOL, worst


# --- errors: located, exit 1, nothing written, no traceback ----------------------------------------------

def _at(*z: float) -> str:
    """A matrix4d[] of translations along z, as a .usda writes it."""
    return "[" + ", ".join(f"( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, {v:g}, 1) )" for v in z) + "]"


ANIMATED = """#usda 1.0
(
    metersPerUnit = 1
    upAxis = "Z"
    timeCodesPerSecond = 24
)

def SkelRoot "Fig"
{
    def Skeleton "Skel" (
        prepend apiSchemas = ["SkelBindingAPI"]
    )
    {
        uniform token[] joints = ["Hips", "Hips/Spine", "Hips/Spine/Head"]
        uniform matrix4d[] restTransforms = REST
        uniform matrix4d[] bindTransforms = BIND
        rel skel:animationSource = </Fig/Skel/Motion>

        def SkelAnimation "Motion"
        {
            uniform token[] joints = ["Hips", "Hips/Spine", "Hips/Spine/Head"]
            float3[] translations.timeSamples = {
                0: [(0, 0, 1), (0, 0, 0.2), (0, 0, 0.3)],
                1: [(0.1, 0, 1), (0, 0, 0.2), (0, 0, 0.3)],
                2: [(0.2, 0, 1), (0, 0, 0.2), (0, 0, 0.3)],
            }
            quatf[] rotations.timeSamples = {
                0: [(1, 0, 0, 0), (1, 0, 0, 0), (1, 0, 0, 0)],
                1: [(1, 0, 0, 0), (0.9961947, 0.08715574, 0, 0), (1, 0, 0, 0)],
                2: [(1, 0, 0, 0), (0.98480775, 0.17364818, 0, 0), (1, 0, 0, 0)],
            }
            half3[] scales = [(1, 1, 1), (1, 1, 1), (1, 1, 1)]
        }
    }
}
""".replace("REST", _at(1, 0.2, 0.3)).replace("BIND", _at(1, 1.2, 1.5))


def test_a_small_animated_stage(tmp_path: Path) -> None:
    (tmp_path / "fig.usda").write_text(ANIMATED)
    assert import_usd(tmp_path / "fig.usda", tmp_path / "fig.mar") == 0
    text = (tmp_path / "fig.mar").read_text()
    assert "fps 24" in text and "frames 0..2" in text
    assert "segment hips parent root length 0.2m" in text and "segment spine parent hips length 0.3m" in text
    assert small_stage_error(tmp_path / "fig.mar", tmp_path / "fig.usda") < 1e-6


def small_stage_error(mar: Path, usd: Path) -> float:
    """ANIMATED's joints against the compile of its import, where Head, Spine's only child and a leaf, is the
    tip of segment spine (its end joint)."""
    ours = leaf_names(world_joints(compile_usd(mar)))
    theirs = leaf_names(world_joints(usd, last=len(ours["root"]) - 1))
    ours["head"] = ours.pop("spine_end")
    assert set(theirs) <= set(ours), (sorted(ours), sorted(theirs))
    return max(float(np.abs(ours[n] - theirs[n]).max()) for n in theirs)


def test_samples_left_out_are_interpolated(tmp_path: Path) -> None:
    """Blender leaves out samples where nothing changes: the frames between are USD's interpolation."""
    (tmp_path / "fig.usda").write_text(ANIMATED.replace("                2: [", "                4: ["))
    assert import_usd(tmp_path / "fig.usda", tmp_path / "fig.mar") == 0
    assert "frames 0..4" in (tmp_path / "fig.mar").read_text()
    assert small_stage_error(tmp_path / "fig.mar", tmp_path / "fig.usda") < 1e-6


def _second_skeleton(text: str) -> str:
    return text + text.replace('"Fig"', '"Other"').replace("</Fig/", "</Other/").split(")\n", 1)[1]


BROKEN = {  # name -> (file, text, extra arguments, code, what the message says, the line it points at)
    "not usd at all": ("walk.usda", "HIERARCHY\nROOT Hips\n", (), "E113", "not a USD stage", 1),
    "a usda syntax error": ("walk.usda", "#usda 1.0\ndef Xform \"a\" {\n  bogus\n}\n", (), "E113",
                            "not a USD stage", 3),
    "no usd extension": ("walk.mar", "marionette 1\n", (), "E113", "no USD extension", 1),
    "crate garbage": ("walk.usdc", "PXR-USDC\x00\x01garbage", (), "E113", "not a USD stage", 1),
    "no skeleton": ("walk.usda", '#usda 1.0\ndef Xform "World"\n{\n}\n', (), "E114", "no UsdSkel Skeleton", 1),
    "several skeletons": ("walk.usda", _second_skeleton(ANIMATED), (), "E114", "has 2 skeletons", 39),
    "no such skeleton": ("walk.usda", ANIMATED, ("--skeleton", "/Fig/Nope"), "E114", "not a Skeleton prim", 1),
    "samples off the grid": ("walk.usda", ANIMATED.replace("                2: [(0.2", "                2.5: [(0.2")
                             .replace("                2: [(1, 0", "                2.5: [(1, 0"), (), "E120",
                             "not on one grid: 2.5 after 1", 19),
    "a joint that moves": ("walk.usda", ANIMATED.replace("1: [(0.1, 0, 1), (0, 0, 0.2), (0, 0, 0.3)]",
                                                         "1: [(0.1, 0, 1), (0, 0, 0.2), (0, 0, 0.5)]"), (),
                           "E120", "`Hips/Spine/Head` moves relative to its parent", 19),
    "two root joints": ("walk.usda", ANIMATED.replace('"Hips", "Hips/Spine", "Hips/Spine/Head"]\n        uniform',
                                                      '"Hips", "Hips/Spine", "Head"]\n        uniform'), (),
                        "E120", "2 root joints", 10),
    "parent after child": ("walk.usda", ANIMATED.replace('"Hips", "Hips/Spine", "Hips/Spine/Head"]\n        uniform',
                                                         '"Hips/Spine", "Hips", "Hips/Spine/Head"]\n        uniform'),
                           (), "E120", "skeleton `/Fig/Skel`", 10),
    "a value that is not a number": ("walk.usda", ANIMATED.replace("1: [(0.1, 0, 1)", "1: [(nan, 0, 1)"), (),
                                     "E120", "not finite numbers at time code 1", 19),
    "no joints": ("walk.usda", '#usda 1.0\ndef Skeleton "Skel"\n{\n}\n', (), "E120", "has no joints", 2),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_problems_are_located(tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str) -> None:
    name, text, extra, code, says, line = BROKEN[case]
    src = tmp_path / name
    src.write_bytes(text.encode("latin-1"))
    assert import_usd(src, tmp_path / "out.mar", *extra) == 1
    err = capsys.readouterr().err
    assert f"{src}:{line}:" in err and f"error[{code}]" in err and says in err, err
    assert "Traceback" not in err and "hint:" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # nothing written


def test_several_skeletons_then_one_chosen(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "two.usda").write_text(_second_skeleton(ANIMATED))
    assert import_usd(tmp_path / "two.usda", tmp_path / "a.mar") == 1
    assert "--skeleton /Fig/Skel" in capsys.readouterr().err
    assert import_usd(tmp_path / "two.usda", tmp_path / "a.mar", "--skeleton", "/Other/Skel") == 0
    assert "/Other/Skel" in (tmp_path / "a.mar").read_text()


def test_onto_options_go_with_onto(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "fig.usda").write_text(ANIMATED)
    assert import_usd(tmp_path / "fig.usda", tmp_path / "fig.mar", "--map", "cmu") == 2
    assert "go with --onto" in capsys.readouterr().err
    assert import_usd(tmp_path / "fig.usda", tmp_path / "fig.mar", "--onto", "std.human") == 1
    assert "error[E111]" in capsys.readouterr().err and not (tmp_path / "fig.mar").exists()
