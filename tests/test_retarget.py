"""Retargeting (`import bvh FILE --onto CLASS`, docs/interchange.md): real files through the real CLI.

The reference side is test_bvh's: the `bvh` package parses the file and the test does BVH forward
kinematics itself. The target side is the compiler's: the scene the import writes is compiled and
its figure posed by the runtime, so what is measured is what plays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_bvh import CMU, CMU_ARGS, Ref, reference

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body, Figure
from marionette_lang.runtime.evaluate import joint_of_segment, pose_figure

UNIT = 0.056444
# Each std.human segment and the BVH points its bone runs between, written out apart from the module's map.
BONES = {f"{side}_{seg}": (f"{s}{a}", f"{s}{b}") for side, s in (("left", "Left"), ("right", "Right"))
         for seg, a, b in (("thigh", "Hip", "Knee"), ("leg", "Knee", "Ankle"), ("foot", "Ankle", "Toe/end"),
                           ("clavicle", "Collar", "Shoulder"), ("arm", "Shoulder", "Elbow"),
                           ("forearm", "Elbow", "Wrist"))}
BONES |= {"left_hand": ("lhand", "LFingers"), "right_hand": ("rhand", "RFingers"), "spine_lumbar": ("Hips", "Chest"),
          "spine_thoracic": ("Chest", "Chest2"), "neck": ("lowerneck", "Head"), "head": ("Head", "Head/end")}
# Segments whose source motion leaves std.human's ranges (appendix B) in this take: the right wrist's
# deviation (x -33..19 deg), the right forearm's z (-70..85 deg) and the neck's flexion (y -5..10 deg) hold
# them and the chains they pull. test_ranges_are_what_holds_them shows the method reaches 3 deg without them.
HELD = {"neck", "right_clavicle", "right_arm", "right_forearm", "right_hand"}


def retarget(tmp_path: Path, *args: str, bvh: Path = CMU) -> tuple[Figure, Path]:
    mar = tmp_path / "walk.mar"
    assert main(["import", "bvh", str(bvh), "-o", str(mar), *CMU_ARGS, *args]) == 0
    diags = Diagnostics()
    program = compile_path(mar, diags)
    assert program is not None, [d.message for d in diags.items]
    return program.scenes[0].figures[0], mar


def segment_ends(figure: Figure, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """(F, S, 3) each segment's proximal and distal ends as the runtime poses the figure."""
    posed = pose_figure(figure, np.arange(frames))
    at = posed.transforms[:, joint_of_segment(posed.skel)]
    lengths = np.array([s.length for s in figure.body.segments])
    return at[..., :3, 3], at[..., :3, 3] + at[..., :3, 2] * lengths[:, None]


def direction_errors(ref: Ref, body: Body, start: np.ndarray, end: np.ndarray, bones: dict) -> dict[str, float]:
    """Per segment, the median over frames of the angle (deg) between it and its source bone."""
    out = {}
    for seg, (a, b) in bones.items():
        s = body.index(seg)
        want, got = ref.points[b] - ref.points[a], end[:, s] - start[:, s]
        cos = (want * got).sum(-1) / np.linalg.norm(want, axis=-1) / np.linalg.norm(got, axis=-1)
        out[seg] = float(np.degrees(np.median(np.arccos(np.clip(cos, -1, 1)))))
    return out


def stance(ref: Ref, foot: tuple[str, str], leg: float) -> np.ndarray:
    """Frames where the source stands on a foot, by docs/interchange.md's rule: its lower point within 12%
    of the leg length of the floor (the median lowest foot point), its middle moving under half a leg
    length per second, and inner runs of either kind shorter than 0.05 s (6 frames) turned over."""
    low = np.minimum(ref.points[foot[0]][:, 2], ref.points[foot[1]][:, 2])
    floor = np.median(np.minimum(*(np.minimum(ref.points[f"{s}Ankle"][:, 2], ref.points[f"{s}Toe/end"][:, 2])
                                   for s in ("Left", "Right"))))
    mid = (ref.points[foot[0]] + ref.points[foot[1]]) / 2
    speed = np.linalg.norm(np.gradient(mid, axis=0), axis=-1) * 120
    flags = list((low - floor < 0.12 * leg) & (speed < 0.5 * leg))
    runs, start = [], 0
    for i in range(1, len(flags) + 1):
        if i == len(flags) or flags[i] != flags[start]:
            runs.append((start, i))
            start = i
    for a, b in runs[1:-1]:
        if b - a < 6:
            flags[a:b] = [not flags[a]] * (b - a)
    return np.array(flags)


def grounded(cmu: Ref, body: Body, start: np.ndarray, end: np.ndarray) -> None:
    """Each foot, in the frames the source stands on it, has its sole within 2 cm of the ground."""
    leg = np.linalg.norm(cmu.points["LeftKnee"][0] - cmu.points["LeftHip"][0]) + np.linalg.norm(
        cmu.points["LeftAnkle"][0] - cmu.points["LeftKnee"][0])
    for side, s in (("left", "Left"), ("right", "Right")):
        f = body.index(f"{side}_foot")
        down = stance(cmu, (f"{s}Ankle", f"{s}Toe/end"), leg)
        sole = np.minimum(start[:, f, 2], end[:, f, 2]) - body.segments[f].radius
        print(f"{side} foot: {down.sum()} stance frames, sole within {np.abs(sole[down]).max() * 100:.2f} cm "
              f"of the ground (median {np.median(np.abs(sole[down])) * 100:.2f} cm)")
        assert down.sum() > 300  # the walk stands on each foot most of the time
        assert np.abs(sole[down]).max() <= 0.02


@pytest.fixture(scope="module")
def cmu() -> Ref:
    return reference(CMU, UNIT)


def test_cmu_onto_female_50(tmp_path: Path, cmu: Ref, capsys: pytest.CaptureFixture[str]) -> None:
    figure, _ = retarget(tmp_path, "--onto", "std.human", "--species", "female_50")
    assert "map cmu" in capsys.readouterr().out
    body = figure.body
    assert body.name == "female_50" and body.class_name == "human"
    start, end = segment_ends(figure, 994)
    errors = direction_errors(cmu, body, start, end, BONES)
    print("\nmedian direction error per segment (deg):", {k: round(v, 2) for k, v in errors.items()})
    assert all(v <= 3.0 for k, v in errors.items() if k not in HELD), errors
    assert all(v <= 10.0 for k, v in errors.items() if k in HELD), errors
    grounded(cmu, body, start, end)


def test_ignore_limits_follows_every_bone(tmp_path: Path, cmu: Ref, capsys: pytest.CaptureFixture[str]) -> None:
    """`--ignore-limits`: the take follows every mapped bone within 3 degrees (median over frames), the
    HELD ones too, so HELD is the class's ranges' doing; its stance feet stay within 2 cm of the ground.
    The take is posed here with the runtime's forward kinematics as written: it is past std.human's
    ranges, so a scene plays it only with --clamp."""
    from marionette_lang.core.take import load_take
    from marionette_lang.interchange.retarget_import import find_target
    from marionette_lang.runtime.solve import body_model

    mar = tmp_path / "free.mar"
    assert main(["import", "bvh", str(CMU), "-o", str(mar), *CMU_ARGS, "--onto", "std.human", "--species",
                 "female_50", "--ignore-limits"]) == 0
    capsys.readouterr()
    take = load_take(tmp_path / "free.npz")
    assert take.meta["retarget_limits"] == "ignored" and take.angles is not None and take.root_at is not None
    target = find_target("std.human:female_50", None, mar, Diagnostics())
    assert target is not None
    body = target.body
    m = body_model.model(body)
    rot, origin, _ = body_model.frames(m, body_model.pack(m, take.angles, take.root_at))
    lengths = np.array([seg.length for seg in body.segments])
    start, end = origin, origin + rot[..., 2] * lengths[:, None]
    errors = direction_errors(cmu, body, start, end, BONES)
    print("\n--ignore-limits, median direction error per segment (deg):", {k: round(v, 2) for k, v in errors.items()})
    assert all(v <= 3.0 for v in errors.values()), errors
    grounded(cmu, body, start, end)


def test_other_namings_pick_their_map(tmp_path: Path) -> None:
    """CMU's MotionBuilder names give the same take as the 3dsMax names; Mixamo's (namespaced) are found too."""
    text = CMU.read_text()
    motionbuilder = {"LeftHip": "LeftUpLeg", "LeftKnee": "LeftLeg", "LeftAnkle": "LeftFoot", "LeftToe": "LeftToeBase",
                     "lowerback": "LowerBack", "Chest2": "Spine1", "Chest": "Spine", "lowerneck": "Neck",
                     "Neck": "Neck1", "LeftCollar": "LeftShoulder", "LeftShoulder": "LeftArm",
                     "LeftElbow": "LeftForeArm", "LeftWrist": "LeftHand", "lhand": "LeftFingerBase",
                     "LFingers": "LeftHandIndex1"}
    pairs = {**motionbuilder,
             **{k.replace("Left", "Right"): v.replace("Left", "Right") for k, v in motionbuilder.items()
                if "Left" in k}, "rhand": "RightFingerBase", "RFingers": "RightHandIndex1"}
    renamed = _rename(text, pairs)
    (tmp_path / "mb").mkdir()
    (tmp_path / "mb" / "walk.bvh").write_text(renamed)
    assert main(["import", "bvh", str(CMU), "-o", str(tmp_path / "a.mar"), *CMU_ARGS, "--onto", "std.human"]) == 0
    assert main(["import", "bvh", str(tmp_path / "mb" / "walk.bvh"), "-o", str(tmp_path / "b.mar"), *CMU_ARGS,
                 "--onto", "std.human"]) == 0
    a, b = (np.load(tmp_path / f"{n}.npz") for n in "ab")
    assert np.array_equal(a["angles"], b["angles"]) and np.array_equal(a["root_at"], b["root_at"])
    mixamo = {"Hips": "mixamorig:Hips", "LeftHip": "mixamorig:LeftUpLeg", "LeftKnee": "mixamorig:LeftLeg",
              "LeftAnkle": "mixamorig:LeftFoot", "LeftToe": "mixamorig:LeftToeBase", "lowerback": "mixamorig:Spine",
              "Chest2": "mixamorig:Spine2", "Chest": "mixamorig:Spine1", "lowerneck": "mixamorig:Neck",
              "Head": "mixamorig:Head", "LeftCollar": "mixamorig:LeftShoulder", "LeftShoulder": "mixamorig:LeftArm",
              "LeftElbow": "mixamorig:LeftForeArm", "LeftWrist": "mixamorig:LeftHand",
              "LFingers": "mixamorig:LeftHandMiddle1"}
    pairs = {**mixamo, **{k.replace("Left", "Right").replace("LF", "RF"): v.replace("Left", "Right")
                          for k, v in mixamo.items() if "Left" in k or "LF" in k}}
    (tmp_path / "mixamo.bvh").write_text(_rename(text, pairs))
    assert main(["import", "bvh", str(tmp_path / "mixamo.bvh"), "-o", str(tmp_path / "c.mar"), *CMU_ARGS,
                 "--onto", "std.human"]) == 0
    assert "map mixamo" in (tmp_path / "c.mar").read_text()
    # Blender's USD export spells the namespace with `_` (a prim name has no `:`): the map still matches.
    usd_spelt = {k: v.replace("mixamorig:", "mixamorig_") for k, v in pairs.items()}
    (tmp_path / "mixamo_usd.bvh").write_text(_rename(text, usd_spelt))
    assert main(["import", "bvh", str(tmp_path / "mixamo_usd.bvh"), "-o", str(tmp_path / "d.mar"), *CMU_ARGS,
                 "--onto", "std.human"]) == 0
    assert "map mixamo" in (tmp_path / "d.mar").read_text()
    c, d = (np.load(tmp_path / f"{n}.npz") for n in "cd")
    assert np.array_equal(c["angles"], d["angles"])


def _rename(text: str, pairs: dict[str, str]) -> str:
    """The BVH text with joint names replaced (whole names after JOINT or ROOT only)."""
    lines = []
    for line in text.split("\n"):
        words = line.split()
        if len(words) == 2 and words[0] in ("JOINT", "ROOT") and words[1] in pairs:
            line = line.replace(words[1], pairs[words[1]])
        lines.append(line)
    return "\n".join(lines)


ROBOT = """marionette 1
# A figure that is not std.human: other names, other proportions, no limits.
class robot {
  stature 1.2m
  root rest at 0m 0m 0.6m
  segment pelvis parent root length 0m radius 0.1m
  segment hip_l parent pelvis length 0.1m rest x 90deg limit x 90deg..90deg y 0deg..0deg z 0deg..0deg
  segment upper_l parent hip_l length 0.3m rest x 90deg
  segment lower_l parent upper_l length 0.28m
  segment sole_l parent lower_l length 0.15m rest y -90deg radius 0.02m
  segment hip_r parent pelvis length 0.1m rest x -90deg limit x -90deg..-90deg y 0deg..0deg z 0deg..0deg
  segment upper_r parent hip_r length 0.3m rest x -90deg
  segment lower_r parent upper_r length 0.28m
  segment sole_r parent lower_r length 0.15m rest y -90deg radius 0.02m
  segment trunk parent pelvis length 0.4m
}
"""

ROBOT_MAP = """# robot from CMU's names
root = "Hips"
[bones]
upper_l = "LeftHip"
lower_l = "LeftKnee"
sole_l = ["LeftAnkle", "LeftToe.end"]
upper_r = "RightHip"
lower_r = "RightKnee"
sole_r = ["RightAnkle", "RightToe.end"]
trunk = ["Hips", "Chest2"]
"""
ROBOT_BONES = {"upper_l": ("LeftHip", "LeftKnee"), "lower_l": ("LeftKnee", "LeftAnkle"),
               "sole_l": ("LeftAnkle", "LeftToe/end"), "upper_r": ("RightHip", "RightKnee"),
               "lower_r": ("RightKnee", "RightAnkle"), "sole_r": ("RightAnkle", "RightToe/end"),
               "trunk": ("Hips", "Chest2")}


def test_onto_a_declared_class_with_a_toml_map(tmp_path: Path, cmu: Ref) -> None:
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "robot.mar").write_text(ROBOT)
    (tmp_path / "robot.toml").write_text(ROBOT_MAP)
    figure, mar = retarget(tmp_path, "--onto", str(tmp_path / "figures" / "robot.mar"),
                           "--map", str(tmp_path / "robot.toml"))
    assert 'use "figures/robot.mar"' in mar.read_text()
    assert figure.body.name == "robot"
    start, end = segment_ends(figure, 994)
    errors = direction_errors(cmu, figure.body, start, end, ROBOT_BONES)
    print("\nrobot:", {k: round(v, 3) for k, v in errors.items()})
    assert all(v <= 1.0 for v in errors.values()), errors  # no limits but the hips: every bone is reachable
    root = start[:, 0]
    travel = np.linalg.norm(root[-1, :2] - root[0, :2])
    source = np.linalg.norm(cmu.points["Hips"][-1, :2] - cmu.points["Hips"][0, :2])
    leg = np.linalg.norm(cmu.points["LeftKnee"][0] - cmu.points["LeftHip"][0]) + np.linalg.norm(
        cmu.points["LeftAnkle"][0] - cmu.points["LeftKnee"][0])
    assert travel == pytest.approx(source * 0.58 / leg, rel=1e-3)  # the root's travel scaled by leg length


def test_unknown_joint_in_a_map_is_located(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.toml").write_text('[bones]\nleft_thigh = "LeftHip"\nleft_leg = ["LeftKnee", "LeftAnkel"]\n')
    code = main(["import", "bvh", str(CMU), "-o", str(tmp_path / "x.mar"), *CMU_ARGS, "--onto", "std.human",
                 "--map", str(tmp_path / "bad.toml")])
    err = capsys.readouterr().err
    assert code == 1
    assert f"{tmp_path / 'bad.toml'}:3:25: error[E111]: `LeftAnkel` is not a joint of `131_01.bvh`" in err
    assert "LeftAnkle" in err  # did you mean
    assert not (tmp_path / "x.mar").exists() and not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize(("args", "code", "says"), [
    (("--onto", "std.humans"), "E112", "std.human"),
    (("--onto", "std.human:robot"), "E112", "no class or species"),
    (("--onto", "std.human", "--species", "tall"), "E112", "female_50"),
    (("--onto", "std.spider"), "E111", "no built-in map fits"),
])
def test_onto_problems(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: tuple[str, ...], code: str,
                       says: str) -> None:
    assert main(["import", "bvh", str(CMU), "-o", str(tmp_path / "x.mar"), *CMU_ARGS, *args]) == 1
    err = capsys.readouterr().err
    assert f"error[{code}]" in err and says in err
    assert not (tmp_path / "x.npz").exists()
