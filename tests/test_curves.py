"""Issue 4's curves: eases, splines (C1 and C2 in time), slerp's short arc, tracks, and limits
held on every generated frame, from the runtime's functions up to USD read back with pxr."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import EASES, Body, Clip, Lock, PoseValues, Program, Segment, Track
from marionette_lang.runtime.curves import bspline, ease, hold_limits, quaternion_matrices, spline
from marionette_lang.runtime.inbetween import fixed_axes, sample_clip, sample_figure
from marionette_lang.runtime.rotations import continuous, euler_matrices, euler_quaternions
from marionette_lang.usd.writer import write_scene

SPAN = Span("test.mar", 1, 1, 1, 2)
TIMES = np.array([0.0, 3.0, 11.0, 12.0, 25.0])  # uneven spacing, one interval a single frame long
RNG = np.random.default_rng(4)
VALUES = RNG.uniform(-1.0, 1.0, size=(len(TIMES), 2, 3))  # two segments' angles at five keys


def clip_of(values: np.ndarray, mode: str, eases: tuple[str, ...] = (), tracks: tuple[Track, ...] = (),
            times: np.ndarray = TIMES) -> Clip:
    keys = tuple(PoseValues(tuple(tuple(float(v) for v in seg) for seg in k), (0.0, 0.0, 0.0)) for k in values)
    return Clip("s", 0, 1.0, tuple(int(t) for t in times), keys, SPAN, mode, eases, tracks)


def curve(mode: str, t: np.ndarray, eases: tuple[str, ...] = ()) -> np.ndarray:
    return sample_clip(clip_of(VALUES, mode, eases), t)[0]


def derivative_jump(mode: str, h: float) -> float:
    """The largest jump of the one-sided first derivatives at the inner keys."""
    inner = TIMES[1:-1]
    left = (curve(mode, inner) - curve(mode, inner - h)) / h
    right = (curve(mode, inner + h) - curve(mode, inner)) / h
    return float(np.abs(right - left).max())


def second_derivative_jump(mode: str, h: float) -> float:
    inner = TIMES[1:-1]
    c = curve(mode, inner)
    left = (c - 2 * curve(mode, inner - h) + curve(mode, inner - 2 * h)) / h**2
    right = (curve(mode, inner + 2 * h) - 2 * curve(mode, inner + h) + c) / h**2
    return float(np.abs(right - left).max())


# -- continuity ----------------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["spline", "bspline"])
def test_first_derivative_is_continuous_at_the_keys(mode: str) -> None:
    """C1: the one-sided derivatives' jump at each key vanishes as the step shrinks (linear: it stays)."""
    jumps = [derivative_jump(mode, h) for h in (1e-2, 1e-3, 1e-4)]
    assert jumps[2] < 1e-3 and jumps[2] < jumps[1] / 5 < jumps[0] / 25, jumps
    assert derivative_jump("linear", 1e-4) > 0.05  # the measure does see a kink


def test_bspline_is_c2_and_spline_is_not() -> None:
    jumps = [second_derivative_jump("bspline", h) for h in (1e-2, 1e-3)]
    assert jumps[1] < 1e-2 and jumps[1] < jumps[0] / 5, jumps
    assert second_derivative_jump("spline", 1e-3) > 0.01  # Catmull-Rom's second derivative jumps


def test_spline_passes_through_its_keys_and_holds_outside() -> None:
    np.testing.assert_allclose(curve("spline", TIMES), VALUES, atol=1e-12)
    np.testing.assert_allclose(curve("spline", np.array([-5.0, 40.0])), VALUES[[0, -1]], atol=1e-12)


def test_bspline_stays_within_the_keys_and_meets_the_ends() -> None:
    t = np.linspace(-2.0, 27.0, 3001)
    got = curve("bspline", t)
    assert np.all(got >= VALUES.min(axis=0) - 1e-12) and np.all(got <= VALUES.max(axis=0) + 1e-12)
    np.testing.assert_allclose(curve("bspline", TIMES[[0, -1]]), VALUES[[0, -1]], atol=1e-12)
    assert np.abs(curve("bspline", TIMES[1:-1]) - VALUES[1:-1]).max() > 1e-3  # inner keys: approximated


def test_spline_overshoots_where_bspline_does_not() -> None:
    """A rise to a plateau: Catmull-Rom runs past the plateau, the B-spline never does."""
    times, values = np.array([0.0, 5.0, 10.0]), np.array([0.0, 1.0, 1.0])
    t = np.linspace(0.0, 10.0, 1001)
    assert spline(times, values, t).max() > 1.05
    assert bspline(times, values, t).max() <= 1.0 + 1e-12


# -- eases ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["linear", "in", "out", "in_out"])
def test_eases_keep_their_ends_and_never_turn_back(name: str) -> None:
    u = np.linspace(0.0, 1.0, 1001)
    w = ease(np.full(u.shape, EASES.index(name)), u)
    assert w[0] == 0.0 and w[-1] == 1.0
    assert np.all(np.diff(w) >= 0)
    start, end = (w[1] - w[0]) / u[1], (w[-1] - w[-2]) / u[1]
    assert (start < 0.01) == (name in ("in", "in_out")), start  # slow start
    assert (end < 0.01) == (name in ("out", "in_out")), end  # slow end


def test_hold_is_a_step() -> None:
    u = np.linspace(0.0, 1.0, 11)
    assert ease(np.full(u.shape, EASES.index("hold")), u).tolist() == [0.0] * 10 + [1.0]
    got = curve("linear", np.arange(0.0, 13.0), ("linear", "hold", "linear", "linear", "linear"))
    np.testing.assert_array_equal(got[3:11], np.broadcast_to(VALUES[1], (8, 2, 3)))  # frames 3..10 hold key 1
    np.testing.assert_array_equal(got[11], VALUES[2])  # then jump to key 2


@pytest.mark.parametrize("mode", ["linear", "spline", "bspline", "slerp"])
def test_eases_warp_time_inside_their_interval(mode: str) -> None:
    """An eased curve visits the same values as the plain one, at eased times, and keeps its keys."""
    eases = ("in", "out", "in_out", "in", "linear")
    t = np.linspace(0.0, 25.0, 251)
    eased, plain = curve(mode, t, eases), curve(mode, t)
    np.testing.assert_allclose(eased[::10][[0, 3, 11, 12, 25]], plain[::10][[0, 3, 11, 12, 25]], atol=1e-9)
    u = (t[1:30] - 0.0) / 3.0  # the first interval, eased `in`
    np.testing.assert_allclose(eased[1:30], curve(mode, 3.0 * (2 * u**2 - u**3)), atol=1e-9)


# -- slerp ---------------------------------------------------------------------------------------

def arcs(angles: np.ndarray) -> np.ndarray:
    """Rotation angle between consecutive frames' orientations, per segment."""
    q = continuous(euler_quaternions(angles))
    return 2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=-1)), 0.0, 1.0))


@pytest.mark.parametrize(("a_deg", "b_deg"), [((170.0, 20.0, -100.0), (-20.0, 170.0, 90.0)),
                                              ((0.0, 0.0, 170.0), (0.0, 0.0, -170.0))])
def test_slerp_takes_the_short_arc(a_deg: tuple[float, ...], b_deg: tuple[float, ...]) -> None:
    """Keys far apart in angle space but close as orientations: 190, 150 and 190 degrees apart
    in x, y and z, near the same orientation written the other way, (x + 180, 180 - y, z + 180);
    or a turn from 170deg to -170deg, whose quaternions lie in opposite hemispheres."""
    a, b = np.radians(a_deg), np.radians(b_deg)
    values = np.array([[a], [b]])
    times = np.array([0.0, 20.0])
    t = np.arange(0.0, 21.0)
    got = sample_clip(clip_of(values, "slerp", times=times), t)[0]
    steps = arcs(got)[:, 0]
    qa, qb = euler_quaternions(a), euler_quaternions(b)
    short = 2 * math.acos(abs(float(qa @ qb)))
    assert short < math.pi / 3
    np.testing.assert_allclose(steps, short / 20, atol=1e-9)  # constant speed along the geodesic
    assert steps.sum() < math.pi
    np.testing.assert_array_equal(got[[0, -1], 0], [a, b])  # the keys as written
    linear = sample_clip(clip_of(values, "linear", times=times), t)[0]
    assert arcs(linear)[:, 0].sum() > 2 * short  # the per-angle path is the long way round
    # The angles run on continuously from key a; key b, written the other way round, is met as written
    # at its own frame (the same orientation as where the arc arrives).
    assert np.abs(np.diff(got[:-1], axis=0)).max() < math.radians(2)
    np.testing.assert_allclose(euler_matrices(got[-1]), euler_matrices(got[-2] + (got[-2] - got[-3])), atol=1e-3)


def test_slerp_angles_depend_on_their_time_only() -> None:
    t = np.linspace(-1.0, 26.0, 271)
    whole = curve("slerp", t)
    np.testing.assert_array_equal(curve("slerp", t[5::7]), whole[5::7])
    np.testing.assert_allclose(euler_matrices(curve("slerp", TIMES)), euler_matrices(VALUES), atol=1e-12)


def test_quaternion_matrices_invert_euler_quaternions() -> None:
    angles = RNG.uniform(-math.pi, math.pi, size=(50, 3))
    np.testing.assert_allclose(quaternion_matrices(euler_quaternions(angles)), euler_matrices(angles), atol=1e-12)


# -- through the compiler ------------------------------------------------------------------------

ARM_UP = "pose arm_up for human { left_arm x 10deg y -20deg; left_forearm y -60deg }\n"


def compile_source(tmp_path: Path, script: str, clamp: bool = False, extra: str = "") -> tuple[Program | None,
                                                                                                Diagnostics]:
    src = tmp_path / "t.mar"
    src.write_text(f"use std.human\n{ARM_UP}{extra}{script}\n"
                   "scene hello { figure alice : female_50 { play wave from 0 } }\n", encoding="utf-8")
    diags = Diagnostics()
    return compile_path(src, diags, clamp=clamp), diags


def wave(interpolate: str = "spline", track: str = "", ease: str = "ease in_out") -> str:
    return (f"script wave for human {{\n  interpolate {interpolate}\n  key rest then 12\n"
            f"  key arm_up then 8 {ease}\n  key rest\n{track}}}\n")


TRACK = "  track left_hand {\n    at 0 y 0deg\n    at 6 y 30deg ease out\n    at 14 y -10deg hold\n  }\n"


def figure_angles(program: Program | None, diags: Diagnostics, frames: np.ndarray) -> np.ndarray:
    assert program is not None, [d.message for d in diags.items]
    return sample_figure(program.scene("hello").figures[0], frames)[0]


def test_track_overrides_only_the_axes_it_names(tmp_path: Path) -> None:
    frames = np.arange(0.0, 23.0)
    with_track = figure_angles(*compile_source(tmp_path, wave(track=TRACK)), frames)
    without = figure_angles(*compile_source(tmp_path, wave()), frames)
    program, _ = compile_source(tmp_path, wave(track=TRACK))
    assert program is not None
    body = program.scene("hello").figures[0].body
    hand = body.index("left_hand")
    got = with_track[:, hand, 1]
    np.testing.assert_allclose(got[[0, 6, 14, 20]], np.radians([0.0, 30.0, -10.0, -10.0]), atol=1e-12)
    assert not np.allclose(got, without[:, hand, 1])
    mask = np.ones(with_track.shape[1:], dtype=bool)
    mask[hand, 1] = False
    np.testing.assert_array_equal(with_track[:, mask], without[:, mask])


def test_a_track_past_the_last_key_extends_the_clip(tmp_path: Path) -> None:
    track = "  track left_hand { at 0 y 0deg; at 30 y 20deg }\n"
    program, diags = compile_source(tmp_path, wave(track=track))
    assert program is not None, diags.items
    scene = program.scene("hello")
    assert scene.figures[0].clips[0].length == 30 and scene.end == 30
    hand = scene.figures[0].body.index("left_hand")
    assert figure_angles(program, diags, np.array([30.0, 40.0]))[:, hand, 1] == pytest.approx([math.radians(20)] * 2)


def test_slerp_compiled_turns_the_root_the_short_way(tmp_path: Path) -> None:
    """rest (z 0deg) to z 350deg: 10 degrees the short way (the root is unbounded); the angles run on
    from the first key, and meet the second as written, at its frame."""
    extra = "pose turn for human { root z 350deg }\n"
    program, diags = compile_source(tmp_path, "script wave for human { interpolate slerp; key rest then 9; key turn }",
                                    extra=extra)
    angles = figure_angles(program, diags, np.arange(0.0, 11.0))
    assert not diags.items
    assert arcs(angles)[:, 0].sum() == pytest.approx(math.radians(10.0))
    np.testing.assert_allclose(np.degrees(angles[:, 0, 2]), [0.0, *range(-1, -10, -1), 350.0], atol=1e-9)


def test_slerp_keeps_a_joint_that_cannot_twist_in_its_range(tmp_path: Path) -> None:
    """left_arm's z is fixed at 0deg: the shortest arc between two of its orientations would twist it,
    so joints with a fixed axis are interpolated per angle; free joints (the spine) are slerped."""
    program, diags = compile_source(tmp_path, wave("slerp", ease=""))
    assert program is not None and not diags.items
    figure = program.scene("hello").figures[0]
    clip = figure.clips[0]
    t = np.linspace(0.0, clip.length, 97)
    arm = figure.body.index("left_arm")
    slerped = sample_clip(clip, t, fixed_axes(figure.body))[0]
    unconstrained = sample_clip(clip, t)[0]
    linear = sample_clip(replace(clip, interpolate="linear"), t)[0]
    np.testing.assert_allclose(slerped[:, arm], linear[:, arm], atol=1e-12)
    assert np.abs(unconstrained[:, arm, 2]).max() > math.radians(0.5)  # what the per-angle rule avoids
    assert fixed_axes(figure.body)[arm] and not fixed_axes(figure.body)[figure.body.index("spine_lumbar")]


def test_spline_overshoot_is_an_error_and_clamped_under_clamp(tmp_path: Path) -> None:
    """Keys at the limit, the curve past it: E047; with --clamp W047, and every frame the
    runtime produces lies within the limit, exactly the frames the warning counts clamped."""
    script = "script wave for human {\n  interpolate spline\n  key rest then 4\n  key high then 4\n  key high\n}\n"
    extra = "pose high for human { left_thigh y -120deg }\n"
    program, diags = compile_source(tmp_path, script, extra=extra)
    assert program is None and [d.code for d in diags.errors] == ["E047"]
    program, diags = compile_source(tmp_path, script, clamp=True, extra=extra)
    assert program is not None and [d.code for d in diags.items] == ["W047"]
    figure = program.scene("hello").figures[0]
    thigh = figure.body.index("left_thigh")
    frames = np.arange(0.0, 11.0)
    held = sample_figure(figure, frames)[0][:, thigh, 1]
    raw = sample_clip(figure.clips[0], frames)[0][:, thigh, 1]
    assert held.min() >= math.radians(-120) - 1e-12 and raw.min() < math.radians(-125)
    assert f"clamped on {int(np.sum(held != raw))} frames" in diags.items[0].message
    bsp, diags = compile_source(tmp_path, script.replace("spline", "bspline"), extra=extra)
    assert bsp is not None and not diags.items
    out = tmp_path / "clamped.usda"
    write_scene(program.scene("hello"), out)
    stage = Usd.Stage.Open(str(out))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/hello/alice/Skeleton/Motion"))
    joint = [str(j) for j in anim.GetJointsAttr().Get()].index("root/center_hip/left_hip/left_thigh")
    q = anim.GetRotationsAttr().Get(6.0)[joint]
    got = quaternion_matrices(np.array([*q.GetImaginary(), q.GetReal()]))
    np.testing.assert_allclose(got, euler_matrices(sample_figure(figure, np.array([6.0]))[0][0, thigh]), atol=1e-6)


def test_hold_limits_clamps_wraps_and_locks() -> None:
    """hold_limits: clamp into a limit, then zero a locked axis whose condition fails."""
    angles = np.radians([[[0.0, 0.0, 0.0], [20.0, 10.0, 0.0]], [[-30.0, 0.0, 0.0], [30.0, 380.0, 0.0]]])
    segs = (Segment("root", -1, 0.0, 0.0, (0.0, 0.0, 0.0), (None, None, None), None, SPAN),
            Segment("a", 0, 1.0, 0.1, (0.0, 0.0, 0.0), ((-0.2, 0.2), (0.0, 4.0), None),
                    Lock(0, 1, math.radians(15.0), SPAN), SPAN))
    body = Body("b", "class", "b", ("b",), segs, (0.0, 0.0, 0.0), None, SPAN)
    held, outside, broken = hold_limits(angles, body)
    assert outside[:, 1, 0].tolist() == [True, True] and outside[:, 1, 1].tolist() == [False, True]
    np.testing.assert_allclose(held[1, 1], [0.2, 4.0, 0.0])  # both clamped
    assert broken[:, 1].tolist() == [True, False] and held[0, 1, 0] == 0.0  # y 10deg <= 15deg: x to 0
    np.testing.assert_array_equal(held[:, 0], angles[:, 0])  # no limits, no change


def test_compiled_curves_are_what_usd_holds(tmp_path: Path) -> None:
    """Spline, eases and a track compiled and written: the rotations read back with pxr at generated
    frames equal the runtime's curve, and a tracked joint moving about one axis equals an
    independent Catmull-Rom of its points."""
    program, diags = compile_source(tmp_path, wave(track=TRACK))
    assert program is not None, diags.items
    scene = program.scene("hello")
    out = tmp_path / "wave.usda"
    write_scene(scene, out)
    stage = Usd.Stage.Open(str(out))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/hello/alice/Skeleton/Motion"))
    joints = [str(j) for j in anim.GetJointsAttr().Get()]
    figure = scene.figures[0]
    names = figure.body.names
    frames = np.array([3.0, 10.0, 16.0, 19.0])
    want = sample_figure(figure, frames)[0]
    for n, frame in enumerate(frames):
        rotations = anim.GetRotationsAttr().Get(frame)
        for seg in ("left_arm", "left_forearm", "left_hand"):
            q = rotations[next(i for i, j in enumerate(joints) if j.endswith("/" + seg))]
            got = quaternion_matrices(np.array([*q.GetImaginary(), q.GetReal()]))
            np.testing.assert_allclose(got, euler_matrices(want[n, names.index(seg)]), atol=1e-6)
    # left_hand turns about y only: its matrix is Ry(y), the right-handed rotation by -y.
    pts, vals = np.array([0.0, 6.0, 14.0]), np.radians([0.0, 30.0, -10.0])
    slopes = [(vals[1] - vals[0]) / 6, (vals[2] - vals[0]) / 14]  # one-sided at the first point
    u, h = 3.0 / 6.0, pts[1] - pts[0]  # frame 3: inside point 0's interval, which is not eased
    catmull = ((2 * u**3 - 3 * u**2 + 1) * vals[0] + (u**3 - 2 * u**2 + u) * h * slopes[0]
               + (-2 * u**3 + 3 * u**2) * vals[1] + (u**3 - u**2) * h * slopes[1])
    q = anim.GetRotationsAttr().Get(3.0)[next(i for i, j in enumerate(joints) if j.endswith("/left_hand"))]
    m = quaternion_matrices(np.array([*q.GetImaginary(), q.GetReal()]))
    assert math.atan2(m[2, 0], m[0, 0]) == pytest.approx(catmull, abs=1e-6)
    assert catmull != pytest.approx(vals[0] + u * (vals[1] - vals[0]), abs=1e-3)  # not the straight line
