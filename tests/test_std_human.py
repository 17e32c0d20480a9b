"""std.human against the thesis: body tree, appendix B limits, rest pose, motion directions.

Appendix B is transcribed below as printed (degrees). A limit in std/human.mar must equal the
printed range or a deviation listed in docs/std-human.md; the doc's tables are parsed here so
the doc and the body cannot drift apart. Motions are poses written in the language, compiled
(so the compiler checks them against the limits) and run through the runtime's forward kinematics.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body
from marionette_lang.runtime import fk
from marionette_lang.runtime.skeleton import skeleton

DOC = Path(__file__).resolve().parents[1] / "docs" / "std-human.md"
STATURE = 1.62
AXES = "xyz"

# Chapter 3: the 22 nodes and their fathers.
THESIS_TREE = {
    "root": None,
    "center_hip": "root",
    "left_hip": "center_hip", "left_thigh": "left_hip", "left_leg": "left_thigh", "left_foot": "left_leg",
    "right_hip": "center_hip", "right_thigh": "right_hip", "right_leg": "right_thigh", "right_foot": "right_leg",
    "spine_lumbar": "center_hip", "spine_thoracic": "spine_lumbar",
    "left_clavicle": "spine_thoracic", "left_arm": "left_clavicle", "left_forearm": "left_arm",
    "left_hand": "left_forearm",
    "right_clavicle": "spine_thoracic", "right_arm": "right_clavicle", "right_forearm": "right_arm",
    "right_hand": "right_forearm",
    "neck": "spine_thoracic", "head": "neck",
}

# Appendix B, "JOINT ROTATION LIMITATIONS", as printed: (min, max) in degrees for x, y, z.
# "ENTIRE BODY" is the root.
APPENDIX_B: dict[str, tuple[tuple[float, float], ...]] = {
    "root": ((0, 360), (0, 360), (0, 360)),
    "center_hip": ((0, 360), (0, 360), (0, 360)),
    "left_hip": ((136, 136), (0, 0), (0, 0)),
    "left_thigh": ((0, 48), (-120, 15), (0, 0)),
    "left_leg": ((-50, 50), (0, 135), (0, 0)),
    "left_foot": ((-45, 45), (-110, 40), (0, 0)),
    "right_hip": ((-136, -136), (0, 0), (0, 0)),
    "right_thigh": ((-48, 0), (-120, 15), (0, 0)),
    "right_leg": ((-50, 50), (0, 135), (0, 0)),
    "right_foot": ((-45, 45), (-110, 40), (0, 0)),
    "spine_lumbar": ((-20, 20), (-85, 30), (-38, 38)),
    "spine_thoracic": ((-20, 20), (-85, 30), (-38, 38)),
    "left_clavicle": ((20, 80), (0, 0), (0, 0)),
    "left_arm": ((-120, 50), (-160, 50), (0, 0)),
    "left_forearm": ((0, 0), (-145, 0), (-70, 85)),
    "left_hand": ((-19, 33), (-90, 60), (0, 0)),
    "right_clavicle": ((-80, -20), (0, 0), (0, 0)),
    "right_arm": ((-50, 120), (-160, 50), (0, 0)),
    "right_forearm": ((0, 0), (-145, 0), (-70, 85)),
    "right_hand": ((-33, 19), (-90, 60), (0, 0)),
    "neck": ((-20, 20), (-5, 10), (-45, 45)),
    "head": ((-20, 20), (-5, 15), (-45, 45)),
}

# The knees: "The x-rotation only works if y > 0, else x is locked at 0."
KNEES = ("left_leg", "right_leg")


# --- motion cases -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Motion:
    """A pose (language text) and what it must do: `watch` is a joint (its position moves) or
    `joint:axis` (that frame axis turns); `expect` gives signed world components, e.g. "+x -z"."""

    id: str
    pose: str
    watch: str
    expect: str


MOTIONS = [
    # hip and knee
    Motion("thigh_flexion", "left_thigh y -90deg", "left_leg", "+x +z"),
    Motion("thigh_extension", "left_thigh y 15deg", "left_leg", "-x"),
    Motion("thigh_sagittal_flexion", "left_thigh x 0deg y -90deg", "left_leg", "+x +z"),
    Motion("thigh_abduction", "left_thigh x 0deg", "left_leg", "+y +z"),
    Motion("thigh_adduction", "left_thigh x 48deg", "left_leg", "-y"),
    Motion("knee_flexion", "left_leg y 90deg", "left_foot", "-x +z"),
    Motion("knee_flexion_half", "left_leg y 45deg", "left_foot", "-x +z"),
    # ankle
    Motion("foot_dorsiflexion", "left_foot y -110deg", "left_foot_end", "+z"),
    Motion("foot_plantarflexion", "left_foot y -40deg", "left_foot_end", "-x -z"),
    Motion("foot_toes_in", "left_foot x 45deg", "left_foot_end", "-y"),
    Motion("foot_toes_out", "left_foot x -45deg", "left_foot_end", "+y"),
    # trunk
    Motion("lumbar_flexion", "spine_lumbar y -45deg", "head_end", "+x -z"),
    Motion("thoracic_flexion", "spine_thoracic y -45deg", "head_end", "+x -z"),
    Motion("lumbar_extension", "spine_lumbar y 30deg", "head_end", "-x -z"),
    Motion("lumbar_side_bend", "spine_lumbar x 20deg", "head_end", "+y -z"),
    Motion("thoracic_side_bend", "spine_thoracic x 20deg", "head_end", "+y"),
    Motion("trunk_twist", "spine_lumbar z 38deg", "left_arm", "+x"),
    Motion("trunk_twist_face", "spine_thoracic z 38deg", "head:x", "-y"),
    # shoulder girdle and arm
    Motion("shoulder_elevation", "left_clavicle x 20deg", "left_arm", "+z -y"),
    Motion("arm_abduction_horizontal", "left_arm x 10deg", "left_forearm", "+y +z"),
    Motion("arm_abduction_overhead", "left_arm x -20deg", "left_arm:z", "+y +z"),
    Motion("arm_adduction", "left_arm x 150deg", "left_forearm", "-y +z"),
    Motion("arm_horizontal_flexion", "left_arm x 10deg y -90deg", "left_forearm", "+x +z"),
    Motion("arm_forward", "left_arm x 0deg y -90deg", "left_hand_end", "+x +z"),
    # elbow and wrist
    Motion("elbow_flexion", "left_forearm y -90deg", "left_hand", "+x +z"),
    Motion("elbow_flexion_full", "left_forearm y -145deg", "left_hand", "+x +z"),
    Motion("forearm_twist", "left_forearm z 60deg", "left_hand:x", "+y"),
    Motion("wrist_flexion", "left_hand y -90deg", "left_hand_end", "+x +z"),
    Motion("wrist_extension", "left_hand y 60deg", "left_hand_end", "-x +z"),
    Motion("wrist_ulnar_deviation", "left_hand x 33deg", "left_hand_end", "-y"),
    Motion("wrist_radial_deviation", "left_hand x -19deg", "left_hand_end", "+y"),
    # neck and head
    Motion("neck_flexion", "neck y -5deg", "head:z", "+x"),
    Motion("neck_extension", "neck y 10deg", "head_end", "-x"),
    Motion("head_nod_forward", "head y -5deg", "head:z", "+x"),
    Motion("head_nod_back", "head y 15deg", "head:z", "-x"),
    Motion("neck_side_bend", "neck x 20deg", "head_end", "+y"),
    Motion("head_tilt", "head x 20deg", "head:z", "+y"),
    Motion("neck_turn", "neck z 45deg", "head:x", "-y"),
    Motion("head_turn", "head z 45deg", "head:x", "-y"),
    # the whole figure
    Motion("root_turn", "root z 90deg", "head:x", "-y"),
]

# Poses pinning the non-anatomical readings (docs/std-human.md), compiled with the motions.
EXTRA_POSES = {
    "arm_y_m90": "left_arm y -90deg",
    "arm_y_m160": "left_arm y -160deg",
    "arm_y_50": "left_arm y 50deg",
    "knee_x_bent_little": "left_leg y 10deg x 50deg",
    "knee_bent": "left_leg y 90deg",
    "knee_x_bent": "left_leg y 90deg x 50deg",
    "foot_y_max": "left_foot y 40deg",
    "forearm_z_straight": "left_forearm z 85deg",
    "right_forearm_z_straight": "right_forearm z 85deg",
    "elbow_bent": "left_forearm y -90deg",
    "elbow_bent_twisted": "left_forearm y -90deg z 60deg",
    "thigh_x_flex_45": "left_thigh x 34.25deg y -45deg",
}

POSITION_STEP = 0.01  # m: a watched joint must move at least this much along each expected axis
AXIS_STEP = 0.05  # a watched frame axis must turn at least this much along each expected axis


def parse_pose(text: str) -> dict[tuple[str, int], float]:
    """'left_arm x 10deg y -90deg; neck z 5deg' -> {(segment, axis): degrees}."""
    out: dict[tuple[str, int], float] = {}
    for statement in text.split(";"):
        words = statement.split()
        for axis, value in zip(words[1::2], words[2::2], strict=True):
            out[(words[0], AXES.index(axis))] = float(value.removesuffix("deg"))
    return out


def swap_side(name: str) -> str:
    if name.startswith("left_"):
        return "right_" + name[5:]
    if name.startswith("right_"):
        return "left_" + name[6:]
    return name


def mirror_pose(text: str) -> str:
    """The pose reflected through the sagittal plane (y -> -y): sides swap, x and z negate."""
    parts = []
    for (seg, axis), value in parse_pose(text).items():
        sign = 1 if axis == 1 else -1
        parts.append(f"{swap_side(seg)} {AXES[axis]} {sign * value + 0.0:g}deg")  # no -0
    return "; ".join(parts)


def mirror_expect(expect: str) -> str:
    return " ".join(("-" if w[0] == "+" else "+") + w[1] if w[1] == "y" else w for w in expect.split())


def pose_block(name: str, text: str) -> str:
    lines = "\n".join(f"  {s.strip()}" for s in text.split(";"))
    return f"pose {name} for human {{\n{lines}\n}}\n"


# --- compiling and forward kinematics ----------------------------------------------------------

@dataclass
class Figure:
    body: Body
    frames: dict[str, dict[str, np.ndarray]]  # pose name -> joint name -> 4x4 world transform

    def pos(self, pose: str, joint: str) -> np.ndarray:
        return self.frames[pose][joint][:3, 3]

    def axis(self, pose: str, joint: str, axis: str) -> np.ndarray:
        return self.frames[pose][joint][:3, AXES.index(axis)]


def world_frames(body: Body, angles: np.ndarray, root_at: np.ndarray) -> list[dict[str, np.ndarray]]:
    """(F, S, 3) segment angles -> per frame, joint name -> world transform."""
    skel = skeleton(body)
    local = fk.local_transforms(skel, fk.joint_angles(skel, angles), root_at)
    world = fk.world_transforms(skel, local)
    names = [p.rsplit("/", 1)[-1] for p in skel.paths]
    return [dict(zip(names, frame, strict=True)) for frame in world]


def rest_angles(body: Body) -> np.ndarray:
    return np.array([s.rest for s in body.segments])


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    """Every motion (and its mirror) as a pose, keyed by one script, compiled through std.human."""
    poses = {"rest": None}
    for m in MOTIONS:
        poses[f"m_{m.id}"] = m.pose
        poses[f"r_{m.id}"] = mirror_pose(m.pose)
    poses.update({f"x_{k}": v for k, v in EXTRA_POSES.items()})
    src = ["marionette 1", "use std.human", ""]
    src += [pose_block(name, text) for name, text in poses.items() if text is not None]
    src.append("script all for human {")
    src += [f"  key {name} then 0" for name in list(poses)[:-1]]
    src.append(f"  key {list(poses)[-1]}")
    src.append("}")
    src.append("scene s {\n  figure f : female_50 { play all from 0 }\n}")
    path = tmp_path_factory.mktemp("std_human") / "motions.mar"
    path.write_text("\n".join(src) + "\n")
    diags = Diagnostics()
    program = compile_path(path, diags)
    rendered = "\n".join(diags.render(d) for d in diags.items)
    assert program is not None and not diags.items, rendered
    clip = program.scene("s").figures[0].clips[0]
    assert len(clip.keys) == len(poses)
    body = program.scene("s").figures[0].body
    angles = np.array([k.angles for k in clip.keys])
    root_at = np.array([k.root_at for k in clip.keys])
    frames = world_frames(body, angles, root_at)
    return program, Figure(body, dict(zip(poses, frames, strict=True)))


@pytest.fixture(scope="module")
def program(compiled):
    return compiled[0]


@pytest.fixture(scope="module")
def figure(compiled):
    return compiled[1]


def body_named(program, name: str) -> Body:
    return next(b for b in program.bodies if b.name == name)


@pytest.fixture(scope="module")
def human(program) -> Body:
    return body_named(program, "human")


def deg_limits(seg) -> list[tuple[float, float] | None]:
    return [None if lim is None else (math.degrees(lim[0]), math.degrees(lim[1])) for lim in seg.limits]


# --- docs/std-human.md -------------------------------------------------------------------------

def doc_table(heading: str) -> list[list[str]]:
    """The first markdown table after `heading`, as rows of cells."""
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index(heading):]
    rows = []
    for line in section.splitlines()[1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    return rows[2:]  # header and rule dropped


def parse_range(cell: str) -> tuple[float, float] | None:
    if cell in ("unbounded", "free"):
        return None
    lo, hi = cell.split("..")
    return float(lo), float(hi)


def doc_deviations() -> dict[tuple[str, int], tuple[tuple[float, float], tuple[float, float] | None]]:
    out = {}
    for joint, printed, used, why in doc_table("## Deviations from appendix B"):
        words = joint.replace("`", "").replace(",", " ").split()
        assert why, f"deviation {joint} gives no reason"
        for axis in words[1:]:
            out[(words[0], AXES.index(axis))] = (parse_range(printed), parse_range(used))
    return out


def test_doc_lists_the_shoulder_and_full_circle_deviations():
    devs = doc_deviations()
    assert devs[("left_arm", 0)] == ((-120, 50), (-20, 150))
    assert devs[("right_arm", 0)] == ((-50, 120), (-150, 20))
    for seg in ("root", "center_hip"):
        for axis in range(3):
            assert devs[(seg, axis)] == ((0, 360), None)


# --- (a) the body tree -------------------------------------------------------------------------

def test_std_human_defines_the_class_and_two_species(program):
    assert {(b.name, b.kind) for b in program.bodies} >= {
        ("human", "class"), ("female_50", "species"), ("male_50", "species")}


def test_body_is_the_thesis_tree(human):
    segs = human.segments
    assert len(segs) == 22
    tree = {s.name: (None if s.parent < 0 else segs[s.parent].name) for s in segs}
    assert tree == THESIS_TREE
    assert segs[0].name == "root" and segs[1].name == "center_hip"  # thesis nodes 0 and 1
    assert segs[0].length == 0 and segs[1].length == 0


def test_segment_table_in_doc_matches_the_body(human):
    rows = doc_table("## Segments")
    assert [r[0].strip("`") for r in rows] == list(human.names)
    for name, parent, length, _fraction, radius, rest, lx, ly, lz in rows:
        seg = human.segments[human.index(name.strip("`"))]
        expected_parent = None if seg.parent < 0 else human.segments[seg.parent].name
        assert (None if parent == "-" else parent.strip("`")) == expected_parent
        assert seg.length == pytest.approx(float(length) / 100, abs=1e-9), name
        assert seg.radius == pytest.approx(float(radius) / 100, abs=1e-9), name
        assert np.degrees(seg.rest) == pytest.approx([float(v) for v in rest.split(",")], abs=1e-9), name
        for axis, cell in enumerate((lx, ly, lz)):
            doc = parse_range(cell)
            actual = deg_limits(seg)[axis]
            assert (doc is None) == (actual is None), (name, axis)
            if doc is not None:
                assert actual == pytest.approx(doc, abs=1e-9), (name, axis)


def test_segment_fractions_of_stature_in_doc(human):
    for name, _parent, length, fraction, *_ in doc_table("## Segments"):
        assert float(length) / 100 / STATURE == pytest.approx(float(fraction), abs=5e-4), name


# --- (b) appendix B ----------------------------------------------------------------------------

@pytest.mark.parametrize("segment", list(APPENDIX_B))
def test_limits_are_appendix_b_or_a_documented_deviation(human, segment):
    devs = doc_deviations()
    seg = human.segments[human.index(segment)]
    for axis, printed in enumerate(APPENDIX_B[segment]):
        actual = deg_limits(seg)[axis]
        if actual is not None and actual == pytest.approx(printed, abs=1e-9):
            assert (segment, axis) not in devs, f"{segment} {AXES[axis]}: the doc lists a deviation not made"
            continue
        assert (segment, axis) in devs, f"{segment} {AXES[axis]} is {actual}, appendix B prints {printed}"
        doc_printed, doc_used = devs[(segment, axis)]
        assert doc_printed == printed, f"the doc misquotes appendix B for {segment} {AXES[axis]}"
        if doc_used is None:
            assert actual is None
        else:
            assert actual == pytest.approx(doc_used, abs=1e-9)


def test_every_documented_deviation_names_a_joint_of_appendix_b():
    for seg, axis in doc_deviations():
        assert seg in APPENDIX_B, seg
        assert 0 <= axis < 3


@pytest.mark.parametrize("arm", ["left_arm", "right_arm"])
def test_shoulder_ranges_keep_width_and_shift_by_the_rest_angle(human, arm):
    seg = human.segments[human.index(arm)]
    printed = APPENDIX_B[arm][0]
    used = deg_limits(seg)[0]
    rest = math.degrees(seg.rest[0])
    assert abs(rest) == pytest.approx(100)
    assert used == pytest.approx((printed[0] + rest, printed[1] + rest))
    assert printed[0] <= 0 <= printed[1]  # printed: 0 is the arm at the side
    assert not printed[0] <= rest <= printed[1]  # ... which the rest angle is not


def test_rest_pose_lies_within_every_limit(human):
    for seg in human.segments:
        for axis, lim in enumerate(seg.limits):
            if lim is not None:
                assert lim[0] - 1e-12 <= seg.rest[axis] <= lim[1] + 1e-12, (seg.name, AXES[axis])


def test_knee_lock_rule_on_both_legs(human):
    for seg in human.segments:
        if seg.name in KNEES:
            assert seg.lock is not None, seg.name
            assert (seg.lock.axis, seg.lock.cond_axis, seg.lock.threshold) == (0, 1, 0.0)
        else:
            assert seg.lock is None, seg.name


@pytest.mark.parametrize("knee", KNEES)
def test_knee_lock_is_enforced(tmp_path, knee):
    bad = tmp_path / "bad.mar"
    bad.write_text(f"use std.human\npose p for human {{\n  {knee} x 20deg\n}}\n")
    diags = Diagnostics()
    assert compile_path(bad, diags) is None
    assert any(knee in d.message for d in diags.errors)
    ok = tmp_path / "ok.mar"
    ok.write_text(f"use std.human\npose p for human {{\n  {knee} y 10deg x 20deg\n}}\n")
    diags = Diagnostics()
    assert compile_path(ok, diags) is not None and not diags.has_errors


# --- (c) the rest pose -------------------------------------------------------------------------

UP, DOWN, FORWARD = np.array([0.0, 0, 1]), np.array([0.0, 0, -1]), np.array([1.0, 0, 0])


def test_rest_trunk_neck_and_head_are_upright_facing_x(figure):
    for name in ("center_hip", "spine_lumbar", "spine_thoracic", "neck", "head"):
        assert figure.axis("rest", name, "z") == pytest.approx(UP, abs=1e-12), name
        assert figure.axis("rest", name, "x") == pytest.approx(FORWARD, abs=1e-12), name
        assert figure.pos("rest", name)[:2] == pytest.approx([0, 0], abs=1e-12), name


@pytest.mark.parametrize("side", ["left", "right"])
def test_rest_legs_hang_straight_down(figure, side):
    hip = figure.pos("rest", f"{side}_thigh")
    for name in (f"{side}_thigh", f"{side}_leg"):
        assert figure.axis("rest", name, "z") == pytest.approx(DOWN, abs=1e-12), name
        assert figure.axis("rest", name, "x") == pytest.approx(FORWARD, abs=1e-12), name
    for joint in (f"{side}_leg", f"{side}_foot"):  # knee and ankle straight below the hip
        assert figure.pos("rest", joint)[:2] == pytest.approx(hip[:2], abs=1e-12), joint


@pytest.mark.parametrize("side", ["left", "right"])
def test_rest_feet_point_forward_on_the_ground(figure, side):
    foot = f"{side}_foot"
    assert figure.axis("rest", foot, "z") == pytest.approx(FORWARD, abs=1e-12)
    assert figure.axis("rest", foot, "x") == pytest.approx(UP, abs=1e-12)  # chapter 3: x up
    ankle, toes = figure.pos("rest", foot), figure.pos("rest", f"{foot}_end")
    assert toes[0] > ankle[0] + 0.2  # toes ahead of the ankle
    radius = figure.body.segments[figure.body.index(foot)].radius
    assert min(ankle[2], toes[2]) - radius == pytest.approx(0.0, abs=1e-4)  # sole on z = 0


@pytest.mark.parametrize("side", ["left", "right"])
def test_rest_arms_hang_at_the_sides(figure, side):
    sign = 1 if side == "left" else -1
    shoulder = figure.pos("rest", f"{side}_arm")
    hip = figure.pos("rest", f"{side}_thigh")
    thigh_radius = figure.body.segments[figure.body.index(f"{side}_thigh")].radius
    for name in (f"{side}_arm", f"{side}_forearm", f"{side}_hand"):
        assert figure.axis("rest", name, "z") == pytest.approx(DOWN, abs=1e-12), name
    hand_end = figure.pos("rest", f"{side}_hand_end")
    assert hand_end[2] < shoulder[2] - 0.6  # far below the shoulder
    assert sign * hand_end[1] > sign * hip[1] + thigh_radius  # beside the thigh, outside the hips
    assert shoulder[2] == pytest.approx(0.818 * STATURE, abs=1e-4)  # Winter fig 4.1


def test_rest_head_end_is_at_the_stature(figure):
    assert figure.pos("rest", "head_end") == pytest.approx([0, 0, STATURE], abs=1e-3)


def test_rest_landmark_heights_follow_winter(figure):
    """Hip joint 0.530H, knee 0.285H, ankle 0.039H, chin (top of the neck) 0.870H."""
    for joint, fraction in (("left_thigh", 0.530), ("left_leg", 0.285), ("left_foot", 0.039), ("head", 0.870)):
        assert figure.pos("rest", joint)[2] == pytest.approx(fraction * STATURE, abs=2e-4), joint


MIRROR = np.diag([1.0, -1.0, 1.0])


def assert_mirrored(frames_a: dict, frames_b: dict) -> None:
    """frames_b is frames_a reflected through y = 0, with the sides swapped."""
    for name, world in frames_a.items():
        other = frames_b[swap_side(name)]
        assert other[:3, 3] == pytest.approx(MIRROR @ world[:3, 3], abs=1e-12), name
        assert other[:3, :3] == pytest.approx(MIRROR @ world[:3, :3] @ MIRROR, abs=1e-12), name


def test_rest_pose_is_mirror_symmetric(figure):
    assert_mirrored(figure.frames["rest"], figure.frames["rest"])
    for name, world in figure.frames["rest"].items():
        if swap_side(name) == name:
            assert world[1, 3] == pytest.approx(0.0, abs=1e-12), name


def test_species_male_is_female_scaled_by_stature(program):
    female, male = body_named(program, "female_50"), body_named(program, "male_50")
    human = body_named(program, "human")
    k = 1.75 / 1.62
    assert female.segments == human.segments and female.root_at == human.root_at
    assert male.stature == pytest.approx(1.75) and female.stature == pytest.approx(1.62)
    assert np.array(male.root_at) == pytest.approx(k * np.array(female.root_at), rel=1e-12)
    for f, m in zip(female.segments, male.segments, strict=True):
        assert (m.name, m.parent) == (f.name, f.parent)
        assert m.length == pytest.approx(k * f.length, rel=1e-12), f.name
        assert m.radius == pytest.approx(k * f.radius, rel=1e-12), f.name
        assert (m.rest, m.limits, m.lock) == (f.rest, f.limits, f.lock), f.name
    male_frames = world_frames(male, rest_angles(male)[None], np.array([male.root_at]))[0]
    assert male_frames["head_end"][:3, 3] == pytest.approx([0, 0, 1.75], abs=1e-3)
    foot = male.segments[male.index("left_foot")]
    assert male_frames["left_foot"][2, 3] - foot.radius == pytest.approx(0.0, abs=1e-4)


# --- (d) direction of each joint's motion ------------------------------------------------------

def observed_change(figure: Figure, pose: str, watch: str) -> tuple[np.ndarray, float]:
    if ":" in watch:
        joint, axis = watch.split(":")
        return figure.axis(pose, joint, axis) - figure.axis("rest", joint, axis), AXIS_STEP
    return figure.pos(pose, watch) - figure.pos("rest", watch), POSITION_STEP


def assert_motion(figure: Figure, pose: str, watch: str, expect: str) -> None:
    change, step = observed_change(figure, pose, watch)
    for word in expect.split():
        sign = 1 if word[0] == "+" else -1
        value = change[AXES.index(word[1])]
        assert sign * value > step, f"{pose}: {watch} moved {change.round(3)}, expected {expect}"


@pytest.mark.parametrize("motion", MOTIONS, ids=[m.id for m in MOTIONS])
def test_motion_direction(figure, motion):
    assert_motion(figure, f"m_{motion.id}", motion.watch, motion.expect)


@pytest.mark.parametrize("motion", MOTIONS, ids=[m.id for m in MOTIONS])
def test_motion_direction_right_side(figure, motion):
    """The mirrored pose moves the mirrored joint the mirrored way, exactly."""
    watch = ":".join([swap_side(motion.watch.split(":")[0]), *motion.watch.split(":")[1:]])
    assert_motion(figure, f"r_{motion.id}", watch, mirror_expect(motion.expect))
    assert_mirrored(figure.frames[f"m_{motion.id}"], figure.frames[f"r_{motion.id}"])


def test_thigh_and_arm_can_point_straight_ahead(figure):
    assert figure.axis("m_thigh_sagittal_flexion", "left_thigh", "z") == pytest.approx(FORWARD, abs=1e-12)
    assert figure.axis("m_arm_forward", "left_arm", "z") == pytest.approx(FORWARD, abs=1e-12)


def test_forearm_twist_keeps_the_hand_in_place_with_a_straight_elbow(figure):
    for pose in ("m_forearm_twist", "x_forearm_z_straight"):
        assert figure.pos(pose, "left_hand") == pytest.approx(figure.pos("rest", "left_hand"), abs=1e-12)
        assert figure.pos(pose, "left_hand_end") == pytest.approx(figure.pos("rest", "left_hand_end"), abs=1e-12)


# --- non-anatomical readings, kept as printed (docs/std-human.md) -------------------------------

def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_thigh_flexion_axis_is_tilted(figure):
    """thigh y alone flexes about the hip link's y axis, tilted 44 deg: the knee crosses inward."""
    knee = figure.pos("m_thigh_flexion", "left_leg") - figure.pos("rest", "left_leg")
    assert knee == pytest.approx([0.286, -0.198, 0.205], abs=2e-3)
    assert figure.pos("m_thigh_flexion", "left_leg")[1] < 0  # past the midline
    thigh = figure.axis("m_thigh_flexion", "left_thigh", "z")
    assert math.degrees(math.asin(-thigh[2])) == pytest.approx(28.9, abs=0.2)  # below horizontal
    # Lowering x as y goes negative keeps the thigh sagittal: 36 deg of flexion at y -45, x 34.25.
    thigh = figure.axis("x_thigh_x_flex_45", "left_thigh", "z")
    assert abs(thigh[1]) < 2e-3
    assert angle_between(thigh, DOWN) == pytest.approx(35.8, abs=0.2)


def test_arm_y_is_nearly_a_twist_when_hanging(figure):
    """The hanging arm's y turns about the clavicle's y axis, 10 deg off the humerus."""
    clavicle_y = figure.axis("rest", "left_clavicle", "y")
    assert angle_between(clavicle_y, DOWN) == pytest.approx(10.0, abs=1e-9)
    elbow = figure.pos("x_arm_y_m90", "left_forearm") - figure.pos("rest", "left_forearm")
    assert np.linalg.norm(elbow) == pytest.approx(0.074, abs=1e-3)
    assert elbow[0] < 0 and elbow[1] > 0  # back and out, not forward
    for pose in ("x_arm_y_m90", "x_arm_y_m160", "x_arm_y_50"):
        arm = figure.axis(pose, "left_arm", "z")
        assert angle_between(arm, clavicle_y) == pytest.approx(10.0, abs=1e-9)  # a 10 deg cone
        assert angle_between(arm, DOWN) <= 20.0 + 1e-9


def test_arm_z_would_flex_the_hanging_arm_but_is_fixed(human):
    """The axis that raises the hanging arm forward is z, which appendix B fixes at 0..0."""
    arm = human.segments[human.index("left_arm")]
    assert deg_limits(arm)[2] == (0.0, 0.0)
    angles = rest_angles(human)
    angles[human.index("left_arm"), 2] = math.radians(90)  # not a legal pose: FK only
    frames = world_frames(human, angles[None], np.array([human.root_at]))[0]
    assert frames["left_arm"][:3, 2] @ FORWARD > 0.98


def test_knee_x_swings_the_shank_sideways(figure):
    """leg x turns about the shank's own x axis: a sideways swing, not a tibial twist."""
    ankle = figure.pos("x_knee_x_bent_little", "left_foot") - figure.pos("rest", "left_foot")
    assert ankle[1] < -0.29  # 30 cm inward with the knee bent only 10 deg
    # Knee at 90 deg: x turns the horizontal shank about the vertical thigh axis.
    knee = figure.pos("x_knee_x_bent", "left_leg")
    shank = figure.pos("x_knee_x_bent", "left_foot") - knee
    assert shank[2] == pytest.approx(0.0, abs=1e-9)
    bent = figure.pos("x_knee_bent", "left_foot") - knee
    assert angle_between(shank, bent) == pytest.approx(50.0, abs=1e-9)


def test_foot_plantarflexion_limit_reads_130_degrees(figure):
    toes = figure.axis("x_foot_y_max", "left_foot", "z")
    assert toes[0] < 0 and toes[2] < 0  # toes down and behind the ankle
    assert angle_between(toes, FORWARD) == pytest.approx(130.0, abs=1e-9)


def test_forearm_twist_ranges_are_not_mirror_images(human, figure):
    left = deg_limits(human.segments[human.index("left_forearm")])[2]
    right = deg_limits(human.segments[human.index("right_forearm")])[2]
    assert left == right == (-70.0, 85.0)  # printed identically
    assert (-left[1], -left[0]) != right  # so not mirrored
    # +z turns the hand's x axis toward +Y on both sides: outward on the left, inward on the right.
    assert figure.axis("x_forearm_z_straight", "left_hand", "x")[1] > 0.99
    assert figure.axis("x_right_forearm_z_straight", "right_hand", "x")[1] > 0.99


def test_forearm_z_swings_a_flexed_forearm(figure):
    """With the elbow bent, forearm z turns the forearm about the humerus, moving the hand."""
    moved = figure.pos("x_elbow_bent_twisted", "left_hand") - figure.pos("x_elbow_bent", "left_hand")
    assert np.linalg.norm(moved) > 0.2
    assert figure.pos("x_elbow_bent_twisted", "left_forearm") == pytest.approx(
        figure.pos("x_elbow_bent", "left_forearm"), abs=1e-12)


def test_doc_names_each_non_anatomical_test():
    text = DOC.read_text(encoding="utf-8")
    section = text[text.index("## Where section 5 makes a printed range read non-anatomically"):]
    named = set(re.findall(r"`(test_[a-z0-9_]+)`", section))
    here = {name for name in globals() if name.startswith("test_")}
    assert named and named <= here, named - here
