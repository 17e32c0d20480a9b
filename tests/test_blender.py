"""Blender's USD importer against pxr's evaluation of the same files (SPEC section 6: the output is
judged by what consumers show).

Blender is the `bpy` module pinned in the Makefile, in `.venv-blender` (made by `make test`, never
with usd-core, whose libusd would clash with Blender's). tests/blender_probe.py runs there by
subprocess, once for every file, and hands back JSON: pose-bone heads, point positions, colours
and materials, cameras, the scene's rate and range. All must agree with pxr's evaluation.
"""

from __future__ import annotations

import importlib.util
import json
import math
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Usd, UsdGeom, UsdSkel
from test_usd_readback import compile_example

from marionette_lang.usd.writer import CAMERA_LENS_MM

ROOT = Path(__file__).resolve().parents[1]
BLENDER_PY = ROOT / ".venv-blender" / "bin" / "python"
PROBE = ROOT / "tests" / "blender_probe.py"
ADDON = ROOT / "editors" / "blender" / "marionette_usd.py"
EXAMPLES = sorted((ROOT / "examples").glob("*.mar"))
SOURCES = [p.stem for p in EXAMPLES] + ["synthetic"]
TOL = 1e-5  # metres: the acceptance line; Blender keeps float32 transforms
FRAMES = 6  # frames compared per file, spread over the scene's range (its first and last among them)

assert EXAMPLES, "no examples/*.mar found"


@dataclass
class File:
    stage: Usd.Stage
    seen: dict  # the probe's JSON for this file

    @property
    def frames(self) -> list[int]:
        return self.seen["frames"]

    def obj(self, path: str) -> dict:
        assert path in self.seen["objects"], f"Blender has no object for {path}: {sorted(self.seen['objects'])}"
        return self.seen["objects"][path]

    def gprim(self, prim: Usd.Prim) -> dict:
        """Blender's object for a Points or BasisCurves prim. Blender's importer merges an Xform
        whose only child is a gprim into one object named after the Xform (`merge_parent_xform`,
        on by default): a leaf joint's Xform and its segment's Points, so that object is it."""
        path, parent = str(prim.GetPath()), prim.GetParent()
        if path not in self.seen["objects"] and parent.IsA(UsdGeom.Xform) and len(parent.GetChildren()) == 1:
            path = str(parent.GetPath())
        return self.obj(path)




@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, File]:
    """Every source compiled, then all imported by one Blender process (its start-up is the cost)."""
    assert BLENDER_PY.exists(), f"{BLENDER_PY} is missing: `make test` makes it (the pinned bpy, Makefile BPY)"
    stages, request = {}, []
    for name in SOURCES:
        usd = compile_example(name, tmp_path_factory.mktemp(name))
        stage = Usd.Stage.Open(str(usd))
        start, end = int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode())
        frames = sorted({round(f) for f in np.linspace(start, end, FRAMES)})
        stages[name] = stage
        request.append({"path": str(usd), "frames": frames})
    folder = tmp_path_factory.mktemp("blender")
    (folder / "request.json").write_text(json.dumps({"addon": str(ADDON), "files": request}), encoding="utf-8")
    proc = subprocess.run([str(BLENDER_PY), str(PROBE), str(folder / "request.json"), str(folder / "seen.json")],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    seen = json.loads((folder / "seen.json").read_text(encoding="utf-8"))
    return {name: File(stages[name], s) for name, s in zip(SOURCES, seen, strict=True)}


def _figures(stage: Usd.Stage) -> list[Usd.Prim]:
    return [p for p in stage.GetDefaultPrim().GetChildren() if p.IsA(UsdSkel.Root)]


def _world(entry: dict, i: int) -> np.ndarray:
    """Blender's world matrix at the i-th frame (mathutils rows are the column-vector matrix's rows)."""
    return np.array(entry["world"][i], dtype=np.float64)


def _apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ m[:3, :3].T + m[:3, 3]


# ------------------------------------------------------------------------------------------------
# The two environments stay apart, and Blender is the pinned one
# ------------------------------------------------------------------------------------------------

def test_blender_venv_is_pinned_and_apart(files: dict[str, File]) -> None:
    pin = re.search(r"^BPY\s*:=\s*bpy==(\S+)$", (ROOT / "Makefile").read_text(encoding="utf-8"), re.M)
    assert pin, "the Makefile pins bpy"
    assert {f.seen["blender"] for f in files.values()} == {pin.group(1)}
    probe = subprocess.run([str(BLENDER_PY), "-c", "import importlib.util as u; print(u.find_spec('pxr'))"],
                           capture_output=True, text=True, timeout=60)
    assert probe.stdout.strip() == "None", "usd-core (or another pxr) is in .venv-blender"
    assert importlib.util.find_spec("bpy") is None, f"bpy is importable in {sys.prefix}"


# ------------------------------------------------------------------------------------------------
# Bones: Blender's armature poses equal UsdSkel's world joint transforms
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", SOURCES)
def test_bone_heads_match_usdskel(files: dict[str, File], name: str) -> None:
    file = files[name]
    cache, worst, checked = UsdSkel.Cache(), 0.0, 0
    for fig in _figures(file.stage):
        cache.Populate(UsdSkel.Root(fig), Usd.PrimDefaultPredicate)
        query = cache.GetSkelQuery(UsdSkel.Skeleton(fig.GetChild("Skeleton")))
        joints = [str(j) for j in query.GetJointOrder()]
        arm = file.obj(f"{fig.GetPath()}/Skeleton")
        assert arm["type"] == "ARMATURE"
        assert [re.sub(r"\.\d+$", "", b) for b in arm["bones"]] == [j.rsplit("/", 1)[-1] for j in joints]
        for i, frame in enumerate(file.frames):
            want = np.array([np.array(m)[3, :3] for m in
                             query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(frame)))])
            got = _apply(_world(arm, i), np.array(arm["heads"][i], dtype=np.float64))
            err = np.abs(got - want).max(axis=1)
            worst = max(worst, float(err.max()))
            joint = joints[int(err.argmax())]
            assert err.max() < TOL, f"{fig.GetName()} frame {frame}: {joint} off by {err.max():.2e} m"
            checked += len(joints)
    assert checked > 0, f"{name}: no joints compared"
    print(f"{name}: {checked} bone heads, max error {worst:.2e} m")


# ------------------------------------------------------------------------------------------------
# Cloud and sticks: every point Blender shows is where pxr puts it (issue 15 item 1), in colour
# ------------------------------------------------------------------------------------------------

POINT_TOL = 1e-4  # metres: the acceptance line for the cloud's and the sticks' points (0.1 mm)
IMPORT_MS = 2000.0  # Blender imports walk.mar's default compile in at most this


def _geometry(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every figure's cloud and stick prims: the Points under its `Cloud` (each in its joint's
    Xform), and its `Sticks`."""
    return [p for fig in _figures(stage)
            for p in [*(c for c in Usd.PrimRange(fig.GetChild("Cloud")) if c.IsA(UsdGeom.Points)),
                      fig.GetChild("Sticks")]]


@pytest.mark.parametrize("name", SOURCES)
def test_cloud_and_stick_points_match_pxr(files: dict[str, File], name: str) -> None:
    """At every compared frame, each point Blender evaluates (object space through its world
    matrix) equals pxr's: the prim's points through `ComputeLocalToWorldTransform` at that time."""
    file = files[name]
    parts = _geometry(file.stage)
    assert parts, f"{name}: no cloud or stick prims"
    worst, count = 0.0, 0
    for prim in parts:
        entry = file.gprim(prim)
        assert entry["type"] == ("POINTCLOUD" if prim.IsA(UsdGeom.Points) else "CURVES"), entry["type"]
        geom = UsdGeom.PointBased(prim)
        for i, frame in enumerate(file.frames):
            time = Usd.TimeCode(frame)
            to_world = np.array(geom.ComputeLocalToWorldTransform(time)).T
            want = _apply(to_world, np.array(geom.GetPointsAttr().Get(time), dtype=np.float64))
            got = np.array(entry["points"][i], dtype=np.float64).reshape(-1, 3)
            assert got.shape == want.shape, f"{prim.GetPath()}: {len(got)} points, pxr {len(want)}"
            err = float(np.abs(_apply(_world(entry, i), got) - want).max())
            assert err < POINT_TOL, f"{prim.GetPath()} frame {frame}: Blender is {err:.2e} m from pxr"
            worst = max(worst, err)
            count += len(want)
    print(f"{name}: {count} cloud and stick points over {len(file.frames)} frames, max error {worst:.2e} m")


@pytest.mark.parametrize("name", SOURCES)
def test_cloud_and_sticks_show_their_display_colour(files: dict[str, File], name: str) -> None:
    """Each prim's `displayColor` reaches Blender as an attribute of the same values, and its
    material reads that attribute into the Principled BSDF's base colour (Blender 5.0's importer
    gives materials to meshes only: the add-on adds it, as docs/usd.md says)."""
    file = files[name]
    for prim in _geometry(file.stage):
        entry = file.gprim(prim)
        primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("displayColor")
        want = np.array(primvar.Get(), dtype=np.float64)
        got = np.array(entry["colours"], dtype=np.float64).reshape(-1, 3)
        if primvar.GetInterpolation() == UsdGeom.Tokens.constant:  # the sticks' one colour, on each curve in Blender
            assert len(got) == len(UsdGeom.BasisCurves(prim).GetCurveVertexCountsAttr().Get())
            want = np.repeat(want, len(got), axis=0)
        assert got.shape == want.shape and np.allclose(got, want, atol=1e-6), f"{prim.GetPath()}: colours differ"
        (material,) = entry["materials"]
        assert material["name"] == "DisplayColor"
        assert ["ShaderNodeAttribute", "displayColor", "Color", "ShaderNodeBsdfPrincipled", "Base Color"] in \
            material["links"], material["links"]


def test_walk_imports_within_two_seconds(files: dict[str, File]) -> None:
    ms = files["walk"].seen["import_ms"]
    assert ms <= IMPORT_MS, f"Blender took {ms:.0f} ms to import walk.mar's default compile"
    print(f"walk: Blender imported the default compile in {ms:.0f} ms")


# ------------------------------------------------------------------------------------------------
# Cameras: the lens a user reads, the same field of view, clipping and placement
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", SOURCES)
def test_cameras_read_as_written(files: dict[str, File], name: str) -> None:
    file = files[name]
    mm = 100.0 * UsdGeom.GetStageMetersPerUnit(file.stage)  # millimetres per tenth of a scene unit
    cams = [p for p in file.stage.GetDefaultPrim().GetChildren() if p.IsA(UsdGeom.Camera)]
    assert cams, f"{name}: no cameras"
    for prim in cams:
        usd = UsdGeom.Camera(prim).GetCamera(Usd.TimeCode.Default())
        cam = file.obj(str(prim.GetPath()))
        assert cam["type"] == "CAMERA" and cam["projection"] == "PERSP"
        assert cam["lens_unit"] == "MILLIMETERS"
        assert cam["lens"] == pytest.approx(CAMERA_LENS_MM, abs=1e-4), f"{prim.GetName()}: lens {cam['lens']} mm"
        assert cam["lens"] == pytest.approx(usd.focalLength * mm, rel=1e-6)
        assert cam["sensor_width"] == pytest.approx(usd.horizontalAperture * mm, rel=1e-6)
        assert cam["sensor_height"] == pytest.approx(usd.verticalAperture * mm, rel=1e-6)
        clip = usd.clippingRange
        assert (cam["clip_start"], cam["clip_end"]) == pytest.approx((clip.min, clip.max), rel=1e-6)
        assert cam["angle_x"] == pytest.approx(math.radians(usd.GetFieldOfView(Gf.Camera.FOVHorizontal)), rel=1e-6)
        assert cam["angle_y"] == pytest.approx(math.radians(usd.GetFieldOfView(Gf.Camera.FOVVertical)), rel=1e-6)
        want = np.array(UsdGeom.XformCache().GetLocalToWorldTransform(prim)).T
        assert np.allclose(_world(cam, 0), want, atol=1e-6), f"{prim.GetName()}: Blender places the camera elsewhere"


# ------------------------------------------------------------------------------------------------
# The scene plays at the stage's rate over the stage's frames (editors/blender/marionette_usd.py)
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", SOURCES)
def test_scene_rate_and_range_from_the_stage(files: dict[str, File], name: str) -> None:
    file, stage = files[name], files[name].stage
    assert file.seen["result"] == ["FINISHED"]
    assert file.seen["fps"] / file.seen["fps_base"] == pytest.approx(stage.GetTimeCodesPerSecond(), rel=1e-9)
    assert (file.seen["frame_start"], file.seen["frame_end"]) == (stage.GetStartTimeCode(), stage.GetEndTimeCode())
    print(f"{name}: imported in {file.seen['import_ms']:.0f} ms at {file.seen['fps']} fps")
