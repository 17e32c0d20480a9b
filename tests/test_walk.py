"""The walk simulation (issue 5): the 13-point walker, its timings, and its mapping onto a body.

The generator is measured from its points alone, the way one would measure a filmed walker:
foot contacts from ankle heights, steps from footprints, lean from the trunk line. The
mapping is checked against the figure's own lengths, and then through the real solver and
forward kinematics back to the same points.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from walk_takes import walk_take

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body
from marionette_lang.core.take import load_take, save_take
from marionette_lang.runtime import fk
from marionette_lang.runtime.evaluate import joint_of_segment
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.runtime.walk import (
    SWAY,
    WALK_POINTS,
    Walker,
    WalkParams,
    points_at,
    walk_frame_count,
    walk_points,
    walk_times,
)
from marionette_lang.runtime.walk_map import WALK_SEGMENTS, figure_torso, missing_segments, rest_distal, walk_targets

P = {name: i for i, name in enumerate(WALK_POINTS)}
SIDES = ("left", "right")
RIGID = [("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("right_shoulder", "right_elbow"),
         ("right_elbow", "right_wrist"), ("left_hip", "left_knee"), ("left_knee", "left_ankle"),
         ("right_hip", "right_knee"), ("right_knee", "right_ankle"), ("left_hip", "right_hip"),
         ("left_shoulder", "right_shoulder")]


def mid(points: np.ndarray, joint: str) -> np.ndarray:
    return 0.5 * (points[:, P[f"left_{joint}"]] + points[:, P[f"right_{joint}"]])


def flat(points: np.ndarray, side: str) -> np.ndarray:
    """(F,) where the foot stands flat: its ankle at the walk's lowest ankle height."""
    z = points[:, [P["left_ankle"], P["right_ankle"]], 2]
    return points[:, P[f"{side}_ankle"], 2] <= z.min() + 1e-9


def landings(points: np.ndarray) -> list[tuple[int, str]]:
    """(frame, side) where a foot comes down after a swing, in order."""
    out = []
    for side in SIDES:
        down = flat(points, side)
        out += [(int(f), side) for f in np.flatnonzero(down[1:] & ~down[:-1]) + 1]
    return sorted(out)


# --- the generator --------------------------------------------------------------------------

def test_default_walk_is_120_frames_holding_six_alternating_steps() -> None:
    points = walk_points(WalkParams(), fps=30)
    assert points.shape == (120, 13, 3) and np.isfinite(points).all()
    # Frame 0 is the left foot's landing: both feet down, the right one behind.
    assert flat(points, "left")[0] and flat(points, "right")[0]
    assert points[0, P["left_ankle"], 0] > points[0, P["right_ankle"], 0]
    events = landings(points)
    assert [side for _, side in events] == ["right", "left"] * 3
    assert events[-1][0] == 119  # the sixth step ends on the last frame


def test_footprints_are_a_step_apart_and_feet_do_not_slide() -> None:
    params = WalkParams()
    points = walk_points(params, fps=30)
    prints = []
    for side in SIDES:
        down = flat(points, side)
        ankle = points[:, P[f"{side}_ankle"]]
        runs = np.split(np.flatnonzero(down), np.flatnonzero(np.diff(np.flatnonzero(down)) > 1) + 1)
        for run in runs:
            np.testing.assert_allclose(ankle[run], np.repeat(ankle[run[:1]], len(run), axis=0), atol=1e-12)
            prints.append((float(ankle[run[0], 0]), side))
    prints.sort()
    assert [s for _, s in prints] == ["right", "left"] * 4
    np.testing.assert_allclose(np.diff([x for x, _ in prints]), params.step, atol=1e-12)


def test_the_centre_hip_advances_one_step_per_step() -> None:
    # Landings fall between frames; at 1000 fps the quantisation is one frame, speed / fps.
    params = WalkParams(timing="even")
    fps = 1000.0
    points = walk_points(params, fps)
    centre = mid(points, "hip")
    frames = [f for f, _ in landings(points)]
    assert len(frames) == params.steps
    advance = np.diff(centre[[0, *frames], 0])
    assert np.abs(advance - params.step).max() <= params.speed / fps
    # The thesis's timing: the whole walk advances exactly steps x step.
    angular = walk_points(WalkParams(), 30)
    assert mid(angular, "hip")[-1, 0] - mid(angular, "hip")[0, 0] == pytest.approx(6 * 0.70, abs=1e-12)


def swing_and_lean(speed: float) -> tuple[float, ...]:
    """Stride (the ankle's fore-and-aft excursion about the centre hip), the thigh's swing (its
    range of angles from the vertical), lean (the trunk line from the vertical, degrees) and the
    arm's swing (the wrist's fore-and-aft excursion about the shoulder)."""
    points = walk_points(WalkParams(speed=speed, timing="even"), fps=240)
    centre = mid(points, "hip")
    ahead = points[:, P["left_ankle"], 0] - centre[:, 0]
    thigh = points[:, P["left_knee"]] - points[:, P["left_hip"]]
    trunk = mid(points, "shoulder") - centre
    lean = np.degrees(np.arctan2(trunk[:, 0], trunk[:, 2])).mean()
    swing = points[:, P["left_wrist"], 0] - points[:, P["left_shoulder"], 0]
    return float(np.ptp(ahead)), float(np.ptp(np.arctan2(thigh[:, 0], -thigh[:, 2]))), float(lean), float(np.ptp(swing))


def test_stride_lean_and_arm_swing_grow_with_speed() -> None:
    slow, normal, fast = (swing_and_lean(v) for v in (0.8, 1.3, 2.0))
    for k in range(4):
        assert slow[k] < normal[k] < fast[k]
    assert slow[2] > 0.0 and fast[2] < 12.0  # lean in degrees: forward, and modest


@pytest.mark.parametrize("timing", ["angular", "even"])
def test_limbs_are_rigid_and_keyed_to_the_torso(timing: str) -> None:
    small = walk_points(WalkParams(timing=timing), fps=30)
    big = walk_points(WalkParams(torso=1.10, timing=timing), fps=30)
    for a, b in RIGID:
        short = np.linalg.norm(small[:, P[a]] - small[:, P[b]], axis=1)
        long = np.linalg.norm(big[:, P[a]] - big[:, P[b]], axis=1)
        assert np.ptp(short) < 1e-12 and np.ptp(long) < 1e-12, (a, b)
        assert long[0] == pytest.approx(2.0 * short[0], rel=1e-12), (a, b)
    for pts, torso in ((small, 0.55), (big, 1.10)):
        np.testing.assert_allclose(np.linalg.norm(mid(pts, "shoulder") - mid(pts, "hip"), axis=1), torso, rtol=1e-12)


def test_even_timing_lasts_steps_times_step_over_speed() -> None:
    params = WalkParams(step=0.65, speed=1.3, steps=4, timing="even")  # 2 s
    for fps in (24.0, 30.0, 59.94):
        count = walk_frame_count(params, fps)
        assert count == round(2.0 * fps) + 1
        t = walk_times(params, fps)
        np.testing.assert_allclose(np.diff(t), 1.0 / fps, rtol=1e-12)
        assert abs(t[-1] - 2.0) <= 0.5 / fps
        # Even in time: the pelvis centre moves the same distance every frame.
        np.testing.assert_allclose(np.diff(mid(walk_points(params, fps), "hip")[:, 0]), 1.3 / fps, rtol=1e-9)


def leg_travel(params: WalkParams, t: np.ndarray) -> np.ndarray:
    """(F - 1,) the legs' summed swing angle between successive frame times, sampled finely."""
    fine = t[:-1, None] + np.diff(t)[:, None] * np.linspace(0.0, 1.0, 200)
    pts = points_at(params, fine.ravel()).reshape(*fine.shape, 13, 3)
    gap = pts[..., [P["left_ankle"], P["right_ankle"]], :] - pts[..., [P["left_hip"], P["right_hip"]], :]
    angle = np.arctan2(gap[..., 0], -gap[..., 2])
    return np.abs(np.diff(angle, axis=1)).sum(axis=(1, 2))


@pytest.mark.parametrize("frames", [2, 57, 120])
def test_angular_timing_gives_frames_at_even_leg_angles(frames: int) -> None:
    params = WalkParams(frames=frames)
    assert walk_frame_count(params, 30) == frames == len(walk_points(params, 30))
    t = walk_times(params, 30)
    assert t[0] == 0.0 and t[-1] == pytest.approx(params.duration, abs=1e-12)
    if frames > 2:
        travel = leg_travel(params, t)
        assert np.ptp(travel) < 0.02 * np.mean(travel)
        assert np.ptp(np.diff(t)) > 0.5 * np.mean(np.diff(t))  # and so uneven in time


def test_hips_and_shoulders_move_on_ellipses() -> None:
    params = WalkParams(timing="even")
    dims = Walker.of(params.torso)
    t = np.linspace(0.0, 2 * params.step / params.speed, 2001)  # one stride
    pts = points_at(params, t)
    for joint, excursion, half in (("hip", 0.03, dims.hip_half), ("shoulder", 0.02, dims.shoulder_half)):
        centre = mid(pts, joint)
        # The pelvis turns about the vertical, the shoulders about the (leaning) trunk.
        trunk = mid(pts, "shoulder") - mid(pts, "hip") if joint == "shoulder" else np.array([[0.0, 0.0, 1.0]])
        across = np.stack([trunk[:, 2], 0 * trunk[:, 0], -trunk[:, 0]], axis=1) / np.linalg.norm(trunk, axis=1)[:, None]
        ahead = {s: np.sum((pts[:, P[f"{s}_{joint}"]] - centre) * across, axis=1) for s in SIDES}
        assert ahead["left"].max() == pytest.approx(excursion, rel=1e-6)
        assert ahead["left"].min() == pytest.approx(-excursion, rel=1e-6)
        np.testing.assert_allclose(ahead["left"], -ahead["right"], atol=1e-12)
        # Relative to the steady progression the path closes on itself and encloses the area of
        # an ellipse of semi-axes `excursion` (along) and the trunk's sway (across).
        x = pts[:, P[f"left_{joint}"], 0] - params.speed * t
        y = pts[:, P[f"left_{joint}"], 1]
        assert x[-1] == pytest.approx(x[0], abs=1e-12) and y[-1] == pytest.approx(y[0], abs=1e-12)
        area = 0.5 * abs(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))
        assert area == pytest.approx(math.pi * excursion * across[:, 0].mean() * SWAY * dims.hip_half, rel=1e-4)
        assert half > excursion
    # Each shoulder swings back as the hip on its side swings forward.
    hips = pts[:, P["left_hip"], 0] - mid(pts, "hip")[:, 0]
    shoulders = pts[:, P["left_shoulder"], 0] - mid(pts, "shoulder")[:, 0]
    assert np.corrcoef(hips, shoulders)[0, 1] < -0.99


def test_no_excursion_keeps_the_girdles_square() -> None:
    pts = walk_points(WalkParams(hip_excursion=0.0, shoulder_excursion=0.0), 30)
    for joint in ("hip", "shoulder"):
        np.testing.assert_allclose(pts[:, P[f"left_{joint}"], 0], mid(pts, joint)[:, 0], atol=1e-12)


def test_arms_swing_against_the_legs() -> None:
    pts = walk_points(WalkParams(timing="even"), 120)
    for side, other in (("left", "right"), ("right", "left")):
        arm = pts[:, P[f"{side}_wrist"], 0] - pts[:, P[f"{side}_shoulder"], 0]
        same = pts[:, P[f"{side}_ankle"], 0] - pts[:, P[f"{side}_hip"], 0]
        opposite = pts[:, P[f"{other}_ankle"], 0] - pts[:, P[f"{other}_hip"], 0]
        assert np.corrcoef(arm, same)[0, 1] < -0.8 < 0.8 < np.corrcoef(arm, opposite)[0, 1]


def test_on_the_ground_and_deterministic() -> None:
    params = WalkParams(step=0.9, speed=2.0, timing="even")
    pts = walk_points(params, 60)
    assert pts[..., 2].min() == pytest.approx(Walker.of(0.55).ankle, abs=1e-12)  # ankles reach the ground
    assert (flat(pts, "left") | flat(pts, "right")).all()  # a walk: never both feet in the air
    assert mid(pts, "hip")[0, 0] == 0.0  # walking along +X from x = 0
    np.testing.assert_array_equal(pts, walk_points(params, 60))


def test_the_points_are_a_take(tmp_path: Path) -> None:
    take = walk_take(WalkParams(), 30)
    save_take(tmp_path / "walk.npz", take)
    back = load_take(tmp_path / "walk.npz")
    assert back.kind == "points" and back.names == WALK_POINTS and back.fps == 30.0
    np.testing.assert_array_equal(back.points, walk_points(WalkParams(), 30))
    assert back.meta["timing"] == "angular"


@pytest.mark.parametrize(("change", "words"), [
    ({"torso": 0.0}, "torso must be positive"),
    ({"torso": float("nan")}, "torso must be positive"),
    ({"step": -0.7}, "step must be positive"),
    ({"speed": 0}, "speed must be positive"),
    ({"steps": 0}, "steps must be a whole number >= 1"),
    ({"steps": 2.5}, "steps must be a whole number >= 1"),
    ({"frames": 1}, "frames must be a whole number >= 2"),
    ({"timing": "fast"}, "timing must be angular or even"),
    ({"hip_excursion": -0.01}, "hip_excursion must lie in 0.."),
    ({"shoulder_excursion": 0.5}, "shoulder_excursion must lie in 0.."),
    ({"step": 3.0}, "too long for a walker of torso 0.55 m"),
])
def test_invalid_parameters_are_refused(change: dict[str, object], words: str) -> None:
    with pytest.raises(ValueError, match=words):
        WalkParams(**change)  # type: ignore[arg-type]


def test_a_frame_rate_is_needed() -> None:
    with pytest.raises(ValueError, match="positive frame rate"):
        walk_frame_count(WalkParams(), 0.0)


# --- the mapping onto a body ----------------------------------------------------------------

BODIES = """marionette 1
use std.human
class robot : human { segment left_leg length 45cm }
class bent : human { segment head parent spine_thoracic }
class flat : human {
  segment left_clavicle length 0cm; segment right_clavicle length 0cm; segment left_thigh length 0cm
}
class stub { segment center_hip parent root length 0cm; segment left_hip parent center_hip length 9cm }
scene s {
  figure ann : female_50 {}
  figure bob : male_50 {}
  figure rob : robot {}
  figure bent : bent {}
  figure flat : flat {}
}
"""


@pytest.fixture(scope="module")
def bodies(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Body]:
    src = tmp_path_factory.mktemp("walk") / "bodies.mar"
    src.write_text(BODIES)
    diags = Diagnostics()
    program = compile_path(src, diags)
    assert program is not None and not diags.has_errors, [diags.render(d) for d in diags.items]
    out = {f.name: f.body for f in program.scene("s").figures}
    out["stub"] = next(b for b in program.bodies if b.name == "stub")
    return out


def test_each_walker_joint_is_the_distal_end_of_its_segment(bodies: dict[str, Body]) -> None:
    body = bodies["ann"]
    assert set(WALK_SEGMENTS) == set(WALK_POINTS)
    rest = rest_distal(body)
    z = {point: rest[body.index(seg), 2] for point, seg in WALK_SEGMENTS.items()}
    # std.human's heights (docs/std-human.md): ankle 0.039 H, knee 0.285 H, hip joint 0.530 H,
    # elbow about 0.632 H, wrist 0.486 H, shoulder 0.818 H, top of the head H (H = 1.62 m).
    for point, frac in (("left_ankle", 0.039), ("left_knee", 0.285), ("left_hip", 0.530), ("left_elbow", 0.632),
                        ("left_wrist", 0.486), ("left_shoulder", 0.818), ("head", 1.0)):
        assert z[point] == pytest.approx(frac * 1.62, abs=0.004), point
        assert z[point.replace("left", "right")] == pytest.approx(z[point], abs=1e-12)


def test_missing_segments_are_named(bodies: dict[str, Body]) -> None:
    assert missing_segments(bodies["ann"]) == [] and missing_segments(bodies["rob"]) == []
    missing = missing_segments(bodies["stub"])
    assert "right_hip" in missing and "head" in missing and "left_hip" not in missing
    with pytest.raises(ValueError, match=r"lacks segments the walk needs .*: right_hip"):
        walk_targets(bodies["stub"], walk_points(WalkParams(), 30))
    # A segment hanging elsewhere than in std.human's tree is missing from where the walk needs it.
    assert missing_segments(bodies["bent"]) == ["head"]


def test_zero_length_links_give_finite_targets(bodies: dict[str, Body]) -> None:
    body = bodies["flat"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division by zero on the way
        targets = walk_targets(body, walk_points(WalkParams(), 30))
    seen = np.isfinite(targets).all(axis=-1)
    assert seen[:, body.index("left_clavicle")].all() and seen[:, body.index("left_leg")].all()
    np.testing.assert_array_equal(targets[:, body.index("left_clavicle")], targets[:, body.index("spine_thoracic")])


@pytest.mark.parametrize("name", ["ann", "bob", "rob"])
def test_targets_keep_the_figures_lengths(bodies: dict[str, Body], name: str) -> None:
    body = bodies[name]
    targets = walk_targets(body, walk_points(WalkParams(), 30))
    seen = np.isfinite(targets).all(axis=-1)
    unseen = {s.name for i, s in enumerate(body.segments) if not seen[:, i].any()}
    assert unseen == {"left_hand", "right_hand", "left_foot", "right_foot"}
    assert seen[:, [i for i, s in enumerate(body.segments) if s.name not in unseen]].all()
    for i, s in enumerate(body.segments):
        if s.parent >= 0 and s.name not in unseen:
            gap = np.linalg.norm(targets[:, i] - targets[:, s.parent], axis=1)
            np.testing.assert_allclose(gap, s.length, atol=1e-9, err_msg=s.name)
    # The root translation is the center hip (both have length 0).
    np.testing.assert_array_equal(targets[:, 0], targets[:, body.index("center_hip")])


@pytest.mark.parametrize(("name", "own"), [("ann", False), ("ann", True), ("rob", False)])
def test_the_figure_stands_on_the_walkers_footprints(bodies: dict[str, Body], name: str, own: bool) -> None:
    body = bodies[name]
    params = WalkParams(torso=figure_torso(body) if own else 0.55, timing="even")
    pts = walk_points(params, 30)
    targets = walk_targets(body, pts)
    rest = rest_distal(body)
    lift = []
    for side in SIDES:
        # Standing feet stand exactly on the walker's footprints, at their rest height above the
        # ground; a swinging foot the figure's leg cannot reach is drawn in toward the hip.
        ankle = targets[:, body.index(f"{side}_leg")]
        ground = rest[body.index(f"{side}_leg"), 2]
        down = flat(pts, side)
        np.testing.assert_allclose(ankle[down], pts[down, P[f"{side}_ankle"]] * [1, 1, 0] + [0, 0, ground], atol=1e-12)
        assert np.abs(ankle[:, :2] - pts[:, P[f"{side}_ankle"], :2]).max() < 0.02
        lift.append(ankle[:, 2] - ground)
    # The legs reach the ground every frame, and the step survives in metres.
    np.testing.assert_allclose(np.min(lift, axis=0), 0.0, atol=1e-9)
    centre = targets[:, body.index("center_hip")]
    end = walk_times(params, 30)[-1]
    assert centre[-1, 0] - centre[0, 0] == pytest.approx(end * params.speed, abs=1e-9)


def test_the_girdles_keep_their_rest_shape(bodies: dict[str, Body]) -> None:
    body = bodies["ann"]
    targets = walk_targets(body, walk_points(WalkParams(), 30))
    rest = rest_distal(body)
    for pair in (("left_hip", "right_hip"), ("left_clavicle", "right_clavicle")):
        a, b = body.index(pair[0]), body.index(pair[1])
        width = np.linalg.norm(targets[:, a] - targets[:, b], axis=1)
        np.testing.assert_allclose(width, np.linalg.norm(rest[a] - rest[b]), atol=1e-12)
    for side in SIDES:
        angle = [clavicle_angle(body, p, side) for p in (targets, rest)]
        np.testing.assert_allclose(angle[0], angle[1], atol=1e-12)


def clavicle_angle(body: Body, points: np.ndarray, side: str) -> np.ndarray:
    """Cosine of the angle between a clavicle and the thoracic spine it hangs from."""
    c, top, chest = (body.index(n) for n in (f"{side}_clavicle", "spine_thoracic", "spine_lumbar"))
    u, v = points[..., c, :] - points[..., top, :], points[..., top, :] - points[..., chest, :]
    return np.sum(u * v, axis=-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)


def outside_limits(body: Body, angles: np.ndarray) -> dict[str, float]:
    """Per segment, the largest excursion (degrees) of solved angles beyond its limits or lock."""
    out = {}
    for i, seg in enumerate(body.segments):
        a = angles[:, i]
        worst = np.zeros(len(a))
        for axis, lim in enumerate(seg.limits):
            if lim is not None:
                t = (a[:, axis] - lim[0]) % (2 * math.pi)
                width = lim[1] - lim[0]
                worst = np.maximum(worst, np.where(t <= width, 0.0, np.minimum(t - width, 2 * math.pi - t)))
        if seg.lock is not None:
            free = a[:, seg.lock.cond_axis] > seg.lock.threshold
            worst = np.maximum(worst, np.where(free, 0.0, np.abs(a[:, seg.lock.axis])))
        if worst.max() > 1e-7:
            out[seg.name] = math.degrees(worst.max())
    return out


@pytest.mark.parametrize(("name", "speed", "timing"), [
    ("ann", 0.8, "even"), ("ann", 1.3, "angular"), ("ann", 2.0, "even"), ("bob", 1.3, "even"), ("rob", 1.3, "even"),
])
def test_the_solver_reproduces_the_walk(bodies: dict[str, Body], name: str, speed: float, timing: str) -> None:
    from marionette_lang.runtime.solve import solve

    body = bodies[name]
    targets = walk_targets(body, walk_points(WalkParams(speed=speed, timing=timing), 30))
    solution = solve(body, targets)
    assert solution.warnings == ()
    skel = skeleton(body)
    world = fk.world_transforms(skel, fk.local_transforms(skel, fk.joint_angles(skel, solution.angles),
                                                         solution.root_at))[:, joint_of_segment(skel)]
    ends = world[..., :3, 3] + skel.lengths[None, :, None] * world[..., :3, 2]
    seen = np.isfinite(targets)
    assert np.abs(ends[seen] - targets[seen]).max() < 1e-6
    # std.human walks inside appendix B's limits (the robot's longer left leg is not std.human).
    if name != "rob":
        assert outside_limits(body, solution.angles) == {}


def test_walks_of_std_human_scale_with_the_figure(bodies: dict[str, Body]) -> None:
    assert figure_torso(bodies["ann"]) == pytest.approx(0.4666, abs=1e-4)
    assert figure_torso(bodies["bob"]) == pytest.approx(0.4666 * 175 / 162, abs=1e-4)
