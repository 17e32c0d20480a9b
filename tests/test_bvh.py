"""BVH import and export (SPEC section 9): real files through the real CLI, read back with pxr.

The reference side never touches marionette_lang's BVH code: the `bvh` package (20tab's reader)
parses each file, and this module does BVH forward kinematics itself (T(p) R, p the OFFSET with each
position channel replacing its axis, as Blender and bvhio read them; R the listed rotations in order,
standard right-handed, degrees), then applies SPEC section 9's up-axis and unit conversion. USD is
evaluated by UsdSkel (SkeletonQuery world transforms).
"""

from __future__ import annotations

import re
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from bvh import Bvh as RefBvh
from pxr import Usd, UsdGeom, UsdSkel

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.take import load_take
from marionette_lang.interchange.bvh import parse_bvh
from marionette_lang.interchange.bvh_import import identifier, unique

TESTS = Path(__file__).resolve().parent
FIXTURES = TESTS / "fixtures" / "bvh"
CMU = TESTS / "data" / "cmu" / "131_01.bvh"
CMU_ARGS = ("--length-unit", "m", "--scale", "0.056444")
UP = {"y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), "z": np.eye(3)}
TOL = 1e-4  # of the figure's height, at every frame (the acceptance line)


@dataclass
class Ref:
    names: list[str]  # BVH joint names, file order
    points: dict[str, np.ndarray]  # joint name (or `name/end` for its End Site) -> (F, 3) world metres
    height: float  # the rest pose's vertical extent, metres


def _rot(axis: str, deg: np.ndarray) -> np.ndarray:
    a = np.radians(deg)
    m = np.tile(np.eye(4), (len(a), 1, 1))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    m[:, j, j], m[:, j, k], m[:, k, j], m[:, k, k] = np.cos(a), -np.sin(a), np.sin(a), np.cos(a)
    return m


def reference(path: Path, unit: float, up: str = "y") -> Ref:
    mocap = RefBvh(path.read_text())
    values = np.array(mocap.frames, dtype=np.float64)
    frames = len(values)
    names: list[str] = []
    points: dict[str, np.ndarray] = {}
    rest: list[np.ndarray] = []
    column = 0

    def visit(node, parent: np.ndarray, parent_rest: np.ndarray) -> None:  # type: ignore[no-untyped-def]
        nonlocal column
        name = " ".join(node.value[1:])
        offset = np.array([float(v) for v in node["OFFSET"]])
        channels = node["CHANNELS"][1:] if any(c.value[0] == "CHANNELS" for c in node.children) else []
        t = np.tile(np.eye(4), (frames, 1, 1))
        t[:, :3, 3] = offset
        r = np.tile(np.eye(4), (frames, 1, 1))
        for k, ch in enumerate(channels):
            if ch.endswith("position"):
                t[:, "XYZ".index(ch[0]), 3] = values[:, column + k]  # replaces the OFFSET, as Blender reads it
            else:
                r = r @ _rot(ch[0], values[:, column + k])
        column += len(channels)
        world = parent @ t @ r
        names.append(name)
        points[name] = world[:, :3, 3]
        rest.append(parent_rest + offset)
        for child in node.children:
            if child.value[0] == "End":
                end = np.array([float(v) for v in child["OFFSET"]])
                points[f"{name}/end"] = (world @ np.append(end, 1.0))[:, :3]
                rest.append(parent_rest + offset + end)
            elif child.value[0] == "JOINT":
                visit(child, world, parent_rest + offset)

    visit(next(mocap.root.filter("ROOT")), np.tile(np.eye(4), (frames, 1, 1)), np.zeros(3))
    z = (np.array(rest) @ UP[up].T * unit)[:, 2]
    return Ref(names, {k: v @ UP[up].T * unit for k, v in points.items()}, float(z.max() - z.min()))


def segment_names(bvh_names: list[str]) -> dict[str, str]:
    """SPEC section 9's naming, written out independently (a BVH root called root is the root)."""
    out: dict[str, str] = {}
    taken = {"root"}
    for i, raw in enumerate(bvh_names):
        base = re.sub(r"[^a-z0-9]+", "_", raw.lower())
        base = "_" + base if base[0].isdigit() else base
        if i == 0 and base == "root":
            out[raw] = "root"
            continue
        name, k = base, 2
        while name in taken:
            name, k = f"{base}_{k}", k + 1
        taken.add(name)
        out[raw] = name
    return out


def usd_points(usd: Path, figure: str) -> dict[str, np.ndarray]:
    """UsdSkel's world joint positions at every frame, by the joint path's last element."""
    stage = Usd.Stage.Open(str(usd))
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath(figure)), Usd.PrimDefaultPredicate)
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"{figure}/Skeleton")))
    order = [str(j).rsplit("/", 1)[-1] for j in query.GetJointOrder()]
    frames = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    pos = np.array([[tuple(m.ExtractTranslation()) for m in
                     query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(f)))] for f in frames])
    return {name: pos[:, i] for i, name in enumerate(order)}


def import_compile(tmp_path: Path, bvh: Path, stem: str, *args: str) -> tuple[Path, Path]:
    mar = tmp_path / f"{stem}.mar"
    assert main(["import", "bvh", str(bvh), "-o", str(mar), *args]) == 0
    usd = tmp_path / f"{stem}.usdc"
    assert main(["compile", str(mar), "-o", str(usd)]) == 0
    return mar, usd


def worst(ref: Ref, got: dict[str, np.ndarray]) -> float:
    """The largest position error over joints, End Sites and frames, as a fraction of the height."""
    names = segment_names(ref.names)
    errors = []
    for key, want in ref.points.items():
        joint, _, end = key.partition("/")
        errors.append(np.abs(got[names[joint] + ("_end" if end else "")] - want).max())
    assert len(errors) == len(ref.points)
    return float(max(errors)) / ref.height


CASES = [pytest.param(FIXTURES / "mixed.bvh", (), id="mixed"), pytest.param(FIXTURES / "small.bvh", (), id="small"),
         pytest.param(CMU, CMU_ARGS, id="cmu")]


@pytest.mark.parametrize(("bvh", "args"), CASES)
def test_parse_agrees_with_the_reference_reader(bvh: Path, args: tuple[str, ...]) -> None:
    mine = parse_bvh(bvh.read_bytes(), str(bvh))
    ref = RefBvh(bvh.read_text())
    joints = ref.get_joints()
    assert [j.name for j in mine.joints] == [" ".join(j.value[1:]) for j in joints]
    for m, r in zip(mine.joints, joints, strict=True):
        assert m.offset == tuple(float(v) for v in r["OFFSET"])
        channels = r["CHANNELS"][1:] if any(c.value[0] == "CHANNELS" for c in r.children) else []
        assert list(m.channels) == channels
    np.testing.assert_array_equal(mine.motion, np.array(ref.frames, dtype=np.float64))
    assert mine.frame_time == pytest.approx(ref.frame_time, rel=1e-15)


@pytest.mark.parametrize(("bvh", "args"), CASES)
def test_import_compiles_and_usd_matches_independent_fk(tmp_path: Path, bvh: Path, args: tuple[str, ...]) -> None:
    unit = 0.056444 if args else 0.01
    _, usd = import_compile(tmp_path, bvh, "fig", *args)
    ref = reference(bvh, unit)
    assert worst(ref, usd_points(usd, "/fig/fig")) <= TOL


@pytest.mark.parametrize(("bvh", "args"), CASES)
def test_export_and_reimport_give_the_same_positions(tmp_path: Path, bvh: Path, args: tuple[str, ...]) -> None:
    mar, usd = import_compile(tmp_path, bvh, "fig", *args)
    out = tmp_path / "back.bvh"
    assert main(["export", "bvh", str(mar), "-o", str(out), *args]) == 0
    _, usd2 = import_compile(tmp_path, out, "again", *args)
    first, second = usd_points(usd, "/fig/fig"), usd_points(usd2, "/again/again")
    assert set(first) == set(second)  # the same joints, named the same
    height = reference(bvh, 0.056444 if args else 0.01).height
    assert max(float(np.abs(first[k] - second[k]).max()) for k in first) <= TOL * height
    # The exported file is also right by itself: the reference FK of it is the figure's motion.
    exported = reference(out, 0.056444 if args else 0.01)
    for name, pos in exported.points.items():
        joint, _, end = name.partition("/")
        assert np.abs(first[f"{joint}_end" if end else joint] - pos).max() <= TOL * height


def test_cmu_file_mixes_channel_orders() -> None:
    bvh = parse_bvh(CMU.read_bytes(), str(CMU))
    orders = {j.channels[-3:] for j in bvh.joints[1:]}
    assert ("Zrotation", "Yrotation", "Xrotation") in orders and ("Zrotation", "Xrotation", "Yrotation") in orders
    assert len(bvh.joints) == 31 and len(bvh.motion) == 994 and bvh.fps == pytest.approx(120, abs=1e-3)


def test_take_is_typed_and_links_are_locked(tmp_path: Path) -> None:
    mar, _ = import_compile(tmp_path, FIXTURES / "mixed.bvh", "mixed")
    take = load_take(tmp_path / "mixed.npz")
    diags = Diagnostics()
    program = compile_path(mar, diags)
    assert program is not None, diags.items
    body = program.scene("mixed").figures[0].body
    assert take.class_name == body.name == "mixed" and take.names == body.names and take.fps == 30.0
    assert take.angles is not None and take.angles.shape == (5, len(body.names), 3)
    links = [s for s in body.segments if "_to_" in s.name]
    assert [s.name for s in links] == ["hips_to_spine", "spine_to_neck", "spine_to_left_arm"]
    for seg in links:
        assert all(lim is not None and lim[0] == lim[1] for lim in seg.limits)
        assert (take.angles[:, body.index(seg.name)] == np.array(seg.rest)).all()
    assert all(lim is None for s in body.segments if s not in links for lim in s.limits)  # no other limits
    text = mar.read_text()
    assert text.startswith("marionette 1\n") and 'take "mixed.npz"' in text and "frames 0..4" in text


def test_up_z_and_length_units(tmp_path: Path) -> None:
    _, usd = import_compile(tmp_path, FIXTURES / "mixed.bvh", "zup", "--up", "z", "--length-unit", "in")
    assert worst(reference(FIXTURES / "mixed.bvh", 0.0254, "z"), usd_points(usd, "/zup/zup")) <= TOL


def test_names_follow_spec_rule() -> None:
    assert identifier("LeftUpLeg", "j") == "leftupleg"
    assert identifier("Left  Arm.R", "j") == "left_arm_r"
    assert identifier("2nd toe", "j") == "_2nd_toe"
    assert identifier("", "joint") == "joint"
    assert unique(["a", "a", "root", "a_2", "a"], {"root"}) == ["a", "a_2", "root_2", "a_2_2", "a_3"]


def test_keyword_names_compile(tmp_path: Path) -> None:
    words = ["rest", "at", "key", "take", "x", "segment", "parent", "length", "limit", "lock", "scene", "then"]
    lines = ["HIERARCHY"]
    for i, w in enumerate(words):
        channels = "3 Zrotation Yrotation Xrotation" if i else "6 Xposition Yposition Zposition Zrotation Xrotation " \
            "Yrotation"
        lines += [f"{'ROOT' if i == 0 else 'JOINT'} {w}", "{", f"OFFSET 0 {i and 3} 0", f"CHANNELS {channels}"]
    lines += ["End Site", "{", "OFFSET 0 2 0", "}", *["}"] * len(words), "MOTION", "Frames: 2", "Frame Time: 0.0333667"]
    count = 3 + 3 * len(words)
    lines += [" ".join(["0"] * count), " ".join(str(k % 7) for k in range(count))]
    src = tmp_path / "keywords.bvh"
    src.write_text("\n".join(lines) + "\n")
    mar, usd = import_compile(tmp_path, src, "take")  # the class, scene and figure are called `take` too
    assert f"fps {1 / 0.0333667!r}\n" in mar.read_text()
    stage = Usd.Stage.Open(str(usd))
    assert stage.GetTimeCodesPerSecond() == pytest.approx(1 / 0.0333667)
    assert worst(reference(src, 0.01), usd_points(usd, "/take/take")) <= TOL


BAD = [  # fixture, code, line, column, a piece of the message
    ("truncated_hierarchy.bvh", "E101", 9, 43, "the file ends inside the block of joint `Chest`"),
    ("cut_at_frame_time.bvh", "E101", 18, 12, "the file ends where the frame time should follow"),
    ("not_bvh.bvh", "E101", 1, 1, "expected `HIERARCHY`, found `ply`"),
    ("unknown_keyword.bvh", "E101", 6, 2, "unexpected `JIONT` in the block of joint `Hips`"),
    ("bad_offset.bvh", "E102", 8, 12, "should be a number, not `five`"),
    ("unknown_channel.bvh", "E103", 9, 24, "unknown channel `Xrotaton`"),
    ("channel_count.bvh", "E103", 9, 12, "`CHANNELS 3` of joint `Chest` names 2 channel(s)"),
    ("moving_position.bvh", "E104", 10, 3, "`Neck` moves along its Xposition channel (frame 1, line 25)"),
    ("frames_zero.bvh", "E105", 17, 9, "`Frames: 0`"),
    ("frame_time_zero.bvh", "E105", 18, 13, "`Frame Time: 0` is not a rate from 0.001 to 100000 fps"),
    ("frames_huge.bvh", "E106", 17, 9, "this file can hold at most 3 frames"),
    ("wrong_count.bvh", "E107", 20, 1, "line 20 holds 8 values; each frame has 9 channels"),
    ("truncated_motion.bvh", "E107", 20, 1, "line 20 holds 5 values"),
    ("truncated_motion.bvh", "E108", 20, 1, "the motion ends after 2 of the 3 frames"),
    ("fewer_frames.bvh", "E108", 21, 1, "the motion ends after 3 of the 8 frames"),
    ("extra_frames.bvh", "E108", 21, 1, "line 21 is frame 3"),
    ("nan_value.bvh", "E109", 21, 13, "frame 2 (counted from 0) holds nan for `Hips` Yrotation"),
    ("inf_value.bvh", "E109", 20, 15, "holds inf for `Chest` Zrotation"),
    ("not_a_number.bvh", "E109", 19, 10, "`0,5` is not a number"),
    ("two_roots.bvh", "E110", 16, 1, "a second ROOT"),
]


@pytest.mark.parametrize(("name", "code", "line", "col", "message"), BAD, ids=[f"{b[0]}-{b[1]}" for b in BAD])
def test_bad_bvh_is_located_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str,
                                               code: str, line: int, col: int, message: str) -> None:
    out = tmp_path / "out.mar"
    assert main(["import", "bvh", str(FIXTURES / name), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    head = f"{FIXTURES / name}:{line}:{col}: error[{code}]: "
    assert any(ln.startswith(head) and message in ln for ln in err.splitlines()), err
    assert "hint:" in err and "^" in err
    assert list(tmp_path.iterdir()) == []  # neither the .mar nor the take, nor a temporary file


def test_existing_outputs_survive_a_failed_import(tmp_path: Path) -> None:
    out, take = tmp_path / "out.mar", tmp_path / "out.npz"
    out.write_text("keep"), take.write_bytes(b"keep")
    assert main(["import", "bvh", str(FIXTURES / "truncated_motion.bvh"), "-o", str(out)]) == 1
    assert out.read_text() == "keep" and take.read_bytes() == b"keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mar", "out.npz"]


def test_absurd_frame_count_is_refused_before_allocating() -> None:
    data = (FIXTURES / "small.bvh").read_text().replace("Frames: 3", "Frames: 9999999").encode()
    tracemalloc.start()
    try:
        with pytest.raises(Exception, match="ends after 3 of the 9,999,999 frames"):
            parse_bvh(data, "x.bvh")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000  # 9,999,999 frames x 9 values would be 720 MB


def test_cli_usage_and_outputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    small = str(FIXTURES / "small.bvh")
    assert main(["import", "bvh"]) == 2
    assert main(["import", "bvh", small, "--length-unit", "furlong"]) == 2
    assert main(["import", "fbx", small]) == 2
    assert main(["import", "bvh", small, "-o", str(tmp_path / "x.usda")]) == 1
    assert main(["import", "bvh", str(tmp_path / "missing.bvh"), "-o", str(tmp_path / "x.mar")]) == 1
    err = capsys.readouterr().err
    assert "error[E060]" in err and "error[E100]" in err
    assert main(["import", "bvh", small, "-o", str(tmp_path / "a.mar")]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {tmp_path / 'a.mar'} and a.npz")
    two = tmp_path / "two.mar"
    two.write_text((tmp_path / "a.mar").read_text().replace("  figure a : a {", "  figure b : a { take \"a.npz\" }\n"
                                                            "  figure a : a {"))
    assert main(["export", "bvh", str(two), "-o", str(tmp_path / "x.bvh")]) == 1
    assert main(["export", "bvh", str(two), "--figure", "c", "-o", str(tmp_path / "x.bvh")]) == 1
    err = capsys.readouterr().err
    assert "error[E121]: scene `a` has 2 figures" in err and "figures: b, a" in err
    assert not (tmp_path / "x.bvh").exists()
    assert main(["export", "bvh", str(two), "--figure", "b", "-o", str(tmp_path / "x.bvh")]) == 0
    assert (tmp_path / "x.bvh").read_text().startswith("HIERARCHY\nROOT root\n")


PLACED = """marionette 1
use std.human
pose arm_up for human {
  left_arm      x 10deg  y -20deg
  left_forearm  y -60deg
  root          at 0.1m 0m 0.95m  z 20deg
}
script wave for human {
  key rest   then 4
  key arm_up then 3
  key rest
}
scene placed {
  fps 24
  frames 0..12
  figure ada : human { at 1m 2m 0m; facing 30deg; play wave from 0 }
}
"""


@pytest.mark.parametrize("args", [(), ("--up", "z", "--length-unit", "m")], ids=["y-cm", "z-m"])
def test_export_is_in_world_space(tmp_path: Path, args: tuple[str, ...]) -> None:
    src = tmp_path / "placed.mar"
    src.write_text(PLACED)
    assert main(["compile", str(src), "-o", str(tmp_path / "placed.usdc")]) == 0
    out = tmp_path / "ada.bvh"
    assert main(["export", "bvh", str(src), "--scene", "placed", "--figure", "ada", "-o", str(out), *args]) == 0
    ref = reference(out, 1.0 if args else 0.01, "z" if args else "y")
    got = usd_points(tmp_path / "placed.usdc", "/placed/ada")
    assert len(ref.names) == 22 and ref.names[0] == "root"
    for name, pos in ref.points.items():
        joint, _, end = name.partition("/")
        assert np.abs(got[f"{joint}_end" if end else joint] - pos).max() <= 1e-5, name
    assert "Frame Time: 0.04166666667" in out.read_text()
