"""The solver against the runtime's forward kinematics: positions -> angles -> positions.

Bodies are compiled from source (std.human, and small classes written here); poses go through
runtime.fk, and the solved angles go back through it, so every check is a round trip through the
real forward map of SPEC section 5.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.rotations import euler_matrices
from marionette_lang.runtime.skeleton import Skeleton, skeleton
from marionette_lang.runtime.solve import LengthWarning, solve, steps_for
from marionette_lang.runtime.solve.branch import inside
from marionette_lang.runtime.solve.plan import HELD
from marionette_lang.runtime.solve.rows import angle_rows

CRITTER = """marionette 1
class critter {
  segment body     parent root   length 30cm
  segment neck     parent body   length 10cm
  segment head     parent neck   length 8cm
  segment knot     parent body   length 0cm
  segment leg_a    parent knot   length 20cm
  segment foot_a   parent leg_a  length 15cm
  segment leg_b    parent body   length 20cm  rest x 30deg y -20deg z 10deg
  segment tail     parent root   length 25cm
  segment tail_tip parent tail   length 12cm
}
"""

KNEE = ("marionette 1\nclass bender {\n  segment upper parent root  length 10cm\n"
        "  segment lower parent upper length 10cm  rest y -150deg"
        "  limit x -170deg..170deg y -170deg..170deg z 0deg..0deg  lock x unless y > 0deg\n}\n")


def compile_body(directory: Path, source: str, name: str) -> Body:
    path = directory / f"{name}.mar"
    path.write_text(source, encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None and not diags.errors, "\n".join(diags.render(d) for d in diags.items)
    return next(b for b in program.bodies if b.name == name)


@pytest.fixture(scope="module")
def human(tmp_path_factory) -> Body:
    return compile_body(tmp_path_factory.mktemp("solve"), "marionette 1\nuse std.human\n", "human")


@pytest.fixture(scope="module")
def critter(tmp_path_factory) -> Body:
    return compile_body(tmp_path_factory.mktemp("solve"), CRITTER, "critter")


def joints(skel: Skeleton, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    """(F, J, 3) every joint's position, end joints included."""
    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))[..., :3, 3]


def distal(skel: Skeleton, positions: np.ndarray) -> np.ndarray:
    """(F, S, 3) each segment's distal joint: the origin of a child joint or of its end joint."""
    child = {int(skel.segment_of[skel.parents[j]]): j for j in range(1, skel.size)}
    return positions[:, [child[s] for s in range(len(child))]]


def random_pose(body: Body, rng: np.random.Generator, frames: int) -> np.ndarray:
    """(F, S, 3) angles inside every limit, unbounded axes anywhere; the lock rule kept."""
    angles = np.empty((frames, len(body.segments), 3))
    for i, seg in enumerate(body.segments):
        for axis, lim in enumerate(seg.limits):
            lo, hi = (-math.pi, math.pi) if lim is None else lim
            angles[:, i, axis] = rng.uniform(lo, hi, frames)
        if seg.lock is not None:
            straight = rng.random(frames) < 0.1  # some knees straight: y at the threshold, x locked
            angles[straight, i, seg.lock.cond_axis] = seg.lock.threshold
            angles[angles[:, i, seg.lock.cond_axis] <= seg.lock.threshold, i, seg.lock.axis] = 0.0
    return angles


def smooth_pose(body: Body, rng: np.random.Generator, frames: int, free_twist: bool = False) -> np.ndarray:
    """(F, S, 3) a smooth motion strictly inside the limits. Without `free_twist`, the twists the
    solver cannot observe (z of free segments with no witness) stay 0, and center_hip at rest."""
    t = np.arange(frames) / 30.0
    steps = steps_for(body)
    angles = np.zeros((frames, len(body.segments), 3))
    for i, seg in enumerate(body.segments):
        for axis, lim in enumerate(seg.limits):
            lo, hi = (-3.0, 3.0) if lim is None else lim
            if seg.lock is not None and axis == seg.lock.cond_axis:
                lo = max(lo, seg.lock.threshold + 0.01)
            if i == 0 and axis < 2:
                lo, hi = -0.5, 0.5
            swing = 0.0 if hi == lo else 0.98 * (hi - lo) / 2
            angles[:, i, axis] = (lo + hi) / 2 + swing * np.sin(rng.uniform(0.3, 2.0) * t + rng.uniform(0, 6.3))
        unobserved = steps[i].kind == HELD and steps[i].held == 2 and seg.limits[2] != (0.0, 0.0)
        if not free_twist and (unobserved or seg.name == "center_hip"):
            angles[:, i, 2 if unobserved else slice(None)] = 0.0
    return angles


def in_limits(body: Body, angles: np.ndarray) -> float:
    """The fraction of (frame, segment) angle triples inside their limits and lock rule."""
    return float(np.mean([inside(s, angles[:, s.segment].T) for s in steps_for(body)]))


def test_round_trip_std_human(human, capsys):
    rng = np.random.default_rng(11)
    frames = 5000
    skel = skeleton(human)
    angles = random_pose(human, rng, frames)
    root_at = rng.uniform(-3.0, 3.0, (frames, 3))
    truth = joints(skel, angles, root_at)
    sol = solve(human, distal(skel, truth))
    assert sol.angles.shape == (frames, len(human.segments), 3) and sol.root_at.shape == (frames, 3)
    error = np.abs(joints(skel, sol.angles, sol.root_at) - truth).max()
    assert error < 1e-6
    np.testing.assert_allclose(sol.root_at, root_at, rtol=0, atol=1e-12)
    assert sol.warnings == ()
    with capsys.disabled():
        print(f"\nstd.human round trip: {frames} frames, largest joint error {error:.1e} m; solved angles "
              f"inside the limits: {in_limits(human, sol.angles):.2%} (input: {in_limits(human, angles):.2%})")


def test_round_trip_without_limits_near_gimbal_lock(critter):
    rng = np.random.default_rng(5)
    frames = 3000
    skel = skeleton(critter)
    angles = rng.uniform(-math.pi, math.pi, (frames, len(critter.segments), 3))
    # A third of the frames sit at or next to gimbal lock: x = +-90deg, where y and z turn alike.
    near = rng.random((frames, len(critter.segments))) < 0.33
    angles[..., 0] = np.where(near, rng.choice([-1.0, 1.0], near.shape) * math.pi / 2
                              + rng.choice([0.0, 1e-9, -1e-7, 1e-5], near.shape), angles[..., 0])
    root_at = rng.uniform(-1.0, 1.0, (frames, 3))
    truth = joints(skel, angles, root_at)
    sol = solve(critter, distal(skel, truth))
    assert np.isfinite(sol.angles).all()
    assert np.abs(joints(skel, sol.angles, sol.root_at) - truth).max() < 1e-6
    assert sol.warnings == ()


def test_solving_a_pose_reproduces_its_angles(human):
    """Inside the limits, with the unobservable twists at 0, every angle comes back: the legs and
    the arms through their locked axes, the thoracic spine through the clavicles, the root through
    the fixed hips."""
    rng = np.random.default_rng(3)
    skel = skeleton(human)
    angles = smooth_pose(human, rng, 4000)
    root_at = np.stack([np.linspace(0, 2, 4000), np.zeros(4000), np.full(4000, 0.9)], axis=1)
    sol = solve(human, distal(skel, joints(skel, angles, root_at)))
    np.testing.assert_allclose(sol.angles, angles, rtol=0, atol=1e-9)
    one = solve(human, distal(skel, joints(skel, angles[1234:1235], root_at[1234:1235])))
    np.testing.assert_allclose(one.angles[0], angles[1234], rtol=0, atol=1e-9)


def test_unobserved_twist_is_zero_and_positions_still_match(human):
    rng = np.random.default_rng(8)
    skel = skeleton(human)
    angles = smooth_pose(human, rng, 500, free_twist=True)
    root_at = np.tile([0.0, 0.0, 0.94], (500, 1))
    truth = joints(skel, angles, root_at)
    sol = solve(human, distal(skel, truth))
    assert np.abs(joints(skel, sol.angles, sol.root_at) - truth).max() < 1e-6
    for name in ("spine_lumbar", "neck", "head"):
        assert np.all(sol.angles[:, human.index(name), 2] == 0.0)
    np.testing.assert_allclose(sol.angles[:, human.index("center_hip")], 0.0, atol=0)
    for name in ("left_thigh", "left_leg", "left_foot", "right_foot", "left_clavicle", "right_clavicle"):
        np.testing.assert_allclose(sol.angles[:, human.index(name)], angles[:, human.index(name)], atol=1e-9)


def test_the_lock_rule_picks_the_branch(tmp_path):
    """Of (40, 60) and (140, -120), the second lies nearer the rest (0, -150) but has x free while
    y <= 0, which `lock x unless y > 0deg` forbids."""
    body = compile_body(tmp_path, KNEE, "bender")
    skel = skeleton(body)
    angles = np.radians([[[0, 0, 0], [10, 20, 0], [40, 60, 0]]])
    sol = solve(body, distal(skel, joints(skel, angles, np.zeros((1, 3)))))
    np.testing.assert_allclose(sol.angles, angles, atol=1e-9)
    step = steps_for(body)[2]
    assert not inside(step, np.radians([[140.0], [-120.0], [0.0]]))[0]


def shifted(skel: Skeleton, body: Body, points: np.ndarray, segment: str, scale: np.ndarray) -> np.ndarray:
    """Points with one segment stretched by `scale` per frame, its descendants carried along."""
    out = points.copy()
    s = body.index(segment)
    p = body.segments[s].parent
    move = (points[:, s] - points[:, p]) * (scale[:, None] - 1.0)
    below = {s}
    for i, seg in enumerate(body.segments):
        if seg.parent in below:
            below.add(i)
    out[:, sorted(below)] += move[:, None]
    return out


def test_length_warning_names_the_segment_and_its_worst_frame(human):
    rng = np.random.default_rng(2)
    frames = 300
    skel = skeleton(human)
    points = distal(skel, joints(skel, random_pose(human, rng, frames), np.zeros((frames, 3))))
    scale = np.ones(frames)
    scale[40:60] = 1.08
    scale[50] = 1.3
    scale[70] = 1.04  # inside the 5% tolerance
    sol = solve(human, shifted(skel, human, points, "left_forearm", scale))
    length = human.segments[human.index("left_forearm")].length
    assert sol.warnings == (LengthWarning("left_forearm", 50, pytest.approx(1.3 * length), length, 20),)
    assert solve(human, shifted(skel, human, points, "left_forearm", scale), tolerance=0.35).warnings == ()
    clean = solve(human, points)
    assert clean.warnings == ()
    # Solving goes on: every other joint still lands where it was.
    stretched = solve(human, shifted(skel, human, points, "left_forearm", scale))
    keep = [j for j, path in enumerate(skel.paths) if "left_forearm/" not in path]
    np.testing.assert_allclose(joints(skel, stretched.angles, stretched.root_at)[:, keep],
                               joints(skel, clean.angles, clean.root_at)[:, keep], atol=1e-9)


def test_a_zero_length_segment_warns_past_a_millimetre(human):
    frames = 4
    skel = skeleton(human)
    points = distal(skel, joints(skel, np.tile(np.array([s.rest for s in human.segments]), (frames, 1, 1)),
                                 np.tile(human.root_at, (frames, 1))))
    points[1, 1, 0] += 0.0008  # center_hip's distal point 0.8 mm off the root: no warning
    points[2, 1, 0] += 0.002
    (warning,) = solve(human, points).warnings
    assert (warning.segment, warning.frame, warning.frames, warning.template) == ("center_hip", 2, 1, 0.0)


def test_unobserved_points_keep_rest_angles_and_never_give_nan(human):
    rng = np.random.default_rng(9)
    frames = 400
    skel = skeleton(human)
    angles = smooth_pose(human, rng, frames)
    root_at = rng.uniform(-1, 1, (frames, 3))
    truth = distal(skel, joints(skel, angles, root_at))
    points = truth.copy()
    forearm, hip, thoracic, clavicle = (human.index(n) for n in
                                        ("left_forearm", "left_hip", "spine_thoracic", "right_clavicle"))
    points[10:20, forearm] = np.nan
    points[30:40, 0, 1] = np.nan  # one coordinate missing hides the point
    points[50:60, hip] = np.nan
    points[70:80, thoracic] = np.nan
    points[90:100, clavicle] = np.nan
    points[120] = np.nan
    sol = solve(human, points)
    assert np.isfinite(sol.angles).all() and np.isfinite(sol.root_at).all()
    rest = np.array([s.rest for s in human.segments])
    np.testing.assert_allclose(sol.angles[10:20, forearm], np.tile(rest[forearm], (10, 1)), atol=0)
    np.testing.assert_allclose(sol.root_at[30:40], np.tile(human.root_at, (10, 1)), atol=0)
    np.testing.assert_allclose(sol.angles[30:40, 0], np.tile(rest[0], (10, 1)), atol=0)  # no origin, no fit
    np.testing.assert_allclose(sol.angles[70:80, thoracic], np.tile(rest[thoracic], (10, 1)), atol=0)
    np.testing.assert_allclose(sol.angles[120], rest, atol=1e-12)
    np.testing.assert_allclose(sol.root_at[120], human.root_at, atol=0)
    # Descendants are still solved from their own points: the hand still points at its end.
    hand = human.index("left_hand")
    solved = distal(skel, joints(skel, sol.angles, sol.root_at))
    tip, wrist = solved[10:20, hand], solved[10:20, forearm]
    aim = (tip - wrist) / np.linalg.norm(tip - wrist, axis=1, keepdims=True)
    want = (truth[10:20, hand] - wrist) / np.linalg.norm(truth[10:20, hand] - wrist, axis=1, keepdims=True)
    np.testing.assert_allclose(aim, want, atol=1e-9)
    # One hip (one clavicle) is enough to place the body: only the unseen link's chain moves.
    for seen, lost in ((slice(50, 60), "left_hip/"), (slice(90, 100), "right_clavicle/")):
        keep = [j for j, path in enumerate(skel.paths) if lost not in path]
        got = joints(skel, sol.angles[seen], sol.root_at[seen])[:, keep]
        np.testing.assert_allclose(got, joints(skel, angles[seen], root_at[seen])[:, keep], atol=1e-9)
    clean = slice(200, 400)
    np.testing.assert_allclose(sol.angles[clean], angles[clean], atol=1e-9)


def test_a_point_on_its_proximal_joint_keeps_rest_angles(critter):
    skel = skeleton(critter)
    rng = np.random.default_rng(1)
    points = distal(skel, joints(skel, rng.uniform(-1, 1, (3, len(critter.segments), 3)), np.zeros((3, 3))))
    leg, knot = critter.index("leg_b"), critter.index("knot")
    points[1, leg] = points[1, critter.index("body")]  # leg_b's distal point on its proximal joint
    sol = solve(critter, points)
    assert np.isfinite(sol.angles).all()
    np.testing.assert_allclose(sol.angles[1, leg], critter.segments[leg].rest, atol=0)
    np.testing.assert_allclose(sol.angles[:, knot], np.zeros((3, 3)), atol=0)  # zero length, nothing rigid


def test_points_must_match_the_body(critter):
    with pytest.raises(ValueError, match="points must be"):
        solve(critter, np.zeros((4, 3, 3)))
    empty = solve(critter, np.zeros((0, len(critter.segments), 3)))
    assert empty.angles.shape == (0, len(critter.segments), 3) and empty.root_at.shape == (0, 3)


def test_rotation_rows_are_the_forward_map():
    rng = np.random.default_rng(0)
    angles = rng.uniform(-4, 4, (3, 500))
    np.testing.assert_allclose(angle_rows(angles).transpose(2, 0, 1), euler_matrices(angles.T), atol=1e-15)


@pytest.mark.parametrize("frames", [1, 5])
def test_nothing_observed_gives_the_rest_pose(human, frames):
    """Every point NaN (a take whose markers were all lost): rest angles and translation, no crash."""
    solution = solve(human, np.full((frames, len(human.segments), 3), np.nan))
    rest = np.array([s.rest for s in human.segments])
    np.testing.assert_array_equal(solution.angles, np.broadcast_to(rest, solution.angles.shape))
    np.testing.assert_array_equal(solution.root_at, np.broadcast_to(human.root_at, (frames, 3)))


@pytest.mark.parametrize("frames", [1, 3])
def test_the_input_is_never_modified(human, frames):
    """Unseen points are zeroed in the solver's own copy: a one-frame input, whose transpose needs no
    copy, used to get zeros written over its NaN."""
    skel = skeleton(human)
    rng = np.random.default_rng(12)
    points = distal(skel, joints(skel, random_pose(human, rng, frames), np.zeros((frames, 3))))
    points[:, [human.index("left_forearm"), human.index("neck")]] = np.nan
    points[0, 0, 1] = np.nan
    before = points.copy()
    solve(human, points)
    np.testing.assert_array_equal(points, before)


def test_warnings_false_skips_only_the_length_check(human):
    rng = np.random.default_rng(2)
    frames = 60
    skel = skeleton(human)
    points = distal(skel, joints(skel, random_pose(human, rng, frames), np.zeros((frames, 3))))
    scale = np.ones(frames)
    scale[10:20] = 1.3
    points = shifted(skel, human, points, "left_forearm", scale)
    checked, quiet = solve(human, points), solve(human, points, warnings=False)
    assert checked.warnings and quiet.warnings == ()
    np.testing.assert_array_equal(quiet.angles, checked.angles)
    np.testing.assert_array_equal(quiet.root_at, checked.root_at)


def test_blocks_of_frames_solve_as_one(human, monkeypatch):
    """Long takes are solved a block of frames at a time (solve.rows.blocks); cut small, the blocks
    give the same angles, root translations and warnings."""
    import marionette_lang.runtime.solve.rows as rows

    rng = np.random.default_rng(6)
    frames = 700
    skel = skeleton(human)
    points = distal(skel, joints(skel, random_pose(human, rng, frames), rng.uniform(-1, 1, (frames, 3))))
    points += rng.normal(0, 0.01, points.shape)
    points[rng.random(points.shape[:2]) < 0.1] = np.nan
    whole = solve(human, points)
    monkeypatch.setattr(rows, "BLOCK", 9 * 64)  # 64 frames a block, one segment's row at a time
    cut = solve(human, points)
    np.testing.assert_allclose(cut.angles, whole.angles, rtol=0, atol=1e-12)
    np.testing.assert_allclose(cut.root_at, whole.root_at, rtol=0, atol=0)
    assert cut.warnings == whole.warnings and whole.warnings


def test_one_frame_at_a_time_matches_the_take(human):
    """The live tracker solves each frame alone: the same angles as solving the take, up to the
    whole turns that making a take continuous adds."""
    rng = np.random.default_rng(13)
    frames = 40
    skel = skeleton(human)
    points = distal(skel, joints(skel, random_pose(human, rng, frames), rng.uniform(-1, 1, (frames, 3))))
    points[rng.random(points.shape[:2]) < 0.1] = np.nan
    take = solve(human, points)
    alone = np.concatenate([solve(human, points[f:f + 1], warnings=False).angles for f in range(frames)])
    turns = (alone - take.angles) / (2 * math.pi)
    np.testing.assert_allclose(turns, np.round(turns), rtol=0, atol=1e-12)


def test_euler_pair_is_matrix_euler_and_its_twin():
    from marionette_lang.runtime.rotations import matrix_euler
    from marionette_lang.runtime.solve.orient import euler_pair

    rng = np.random.default_rng(4)
    angles = rng.uniform(-4, 4, (3, 400))
    angles[1, :50] = rng.choice([-1.0, 1.0], 50) * math.pi / 2  # gimbal lock
    rows = angle_rows(angles)
    pair = euler_pair(rows)
    np.testing.assert_array_equal(pair[0], matrix_euler(rows.transpose(2, 0, 1)).T)
    for a in pair:
        np.testing.assert_allclose(angle_rows(a), rows, rtol=0, atol=1e-12)
