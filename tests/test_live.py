"""The live pipeline (tracking.solving.live): simulated frames solved one at a time against the truth and the
offline pipeline, holds through hidden LEDs, the recorder's thread, `marionette record --scene` over a
real pseudo-terminal, and the preview's plumbing in an offscreen window (docs/recording.md)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Scene, Tracker
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.tracking.optics.calibrate import calibrate, grid_lights
from marionette_lang.tracking.optics.camera import MISSING, default_rig, dequantize, quantize, save_rig
from marionette_lang.tracking.simulator.leds import HUMAN_SEGMENTS
from marionette_lang.tracking.simulator.simulate import frame_sizes, simulate_frames
from marionette_lang.tracking.solving.live import LiveSolver
from marionette_lang.tracking.solving.live_take import LiveTake
from marionette_lang.tracking.solving.pipeline import process, read_rig, regular
from marionette_lang.tracking.wire.decode import decode_all
from marionette_lang.tracking.wire.mtake import read_mtake
from marionette_lang.tracking.wire.protocol import Frame, encode_frame

ROOT = Path(__file__).resolve().parents[1]
PATIENCE = 60.0  # seconds before a wait gives up: a guard against hanging, never an assertion about speed
RATE = 120.0
SETTLED = 30  # frames (0.25 s) before errors count: the filter and the first frame's offsets settle
GROUPS = "\n".join(f"  led {3 * g} {3 * g + 1} {3 * g + 2} -> {name}" for g, name in enumerate(HUMAN_SEGMENTS))
NO_BELT = "\n".join(line for line in GROUPS.splitlines() if not line.endswith("center_hip"))

SOURCE = f"""marionette 1
use std.human

tracker suit for human {{
  calibration "rig.json"
  rate 120Hz
  filter lowpass 6Hz
{GROUPS}
}}

tracker beltless for human {{
  calibration "rig.json"
  rate 120Hz
  filter lowpass 6Hz
{NO_BELT}
  derive center_hip = mid(left_hip, right_hip)
}}

pose wave for human {{
  left_arm x 60deg
  left_forearm y -50deg
}}

script waving for human {{
  fps 30
  key rest then 15
  key wave then 15
  key rest
}}

pose spread for human {{
  left_arm x 50deg
  right_arm x -50deg
  left_forearm y -40deg
  right_forearm y -40deg
  spine_lumbar y -10deg
}}

pose bend for human {{
  left_thigh y -30deg
  left_leg y 40deg
  spine_thoracic z 10deg
  right_arm x -30deg
  right_forearm y -60deg
}}

script gesture for human {{
  fps 30
  interpolate bspline
  key rest then 29
  key spread then 29
  key bend then 29
  key rest
}}

scene gesturing {{
  fps 30
  frames 0..89
  figure cy : female_50 {{
    at -0.5m 0m 0m
    play gesture from 0
  }}
}}

scene walking {{
  fps 30
  frames 0..40
  figure ann : female_50 {{
    at -0.7m 0m 0m
    walk {{ steps 2 frames 40 }}
  }}
  figure bob : male_50 {{
    at 0m 1.5m 0m
    play waving from 0
  }}
}}
"""


class Setup:
    """The scene, its trackers and the calibrated rig, compiled from SOURCE in a folder of their own."""

    def __init__(self, folder: Path) -> None:
        truth_rig = default_rig()
        grid = grid_lights()
        uv = truth_rig.project(grid)
        spots = dequantize(quantize(uv + np.random.default_rng(11).normal(0.0, 0.3, uv.shape)))
        save_rig(folder / "rig.json", calibrate(grid, spots, names=[c.name for c in truth_rig.cameras])[0])
        self.file = folder / "scene.mar"
        self.file.write_text(SOURCE)
        diags = Diagnostics()
        program = compile_path(self.file, diags)
        assert program is not None and not diags.errors, [diags.render(d) for d in diags.items]
        self.program = program
        self.scene: Scene = program.scene("walking")
        self.figure: Figure = self.scene.figures[0]
        self.trackers: dict[str, Tracker] = {t.name: t for t in program.trackers}
        self.rig = read_rig(self.trackers["suit"])
        self.data, self.truth = simulate_frames(self.scene, "ann", RATE, occlusion=False, seed=3)
        self.codes = decode_all(self.data)[0].codes()  # (F, C, 128, 2)

    def solver(self, tracker: str = "suit") -> LiveSolver:
        return LiveSolver(self.trackers[tracker], self.figure.body, self.rig)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> Setup:
    return Setup(tmp_path_factory.mktemp("live"))


def joints(setup: Setup, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    """(F, J, 3) joint positions through runtime.fk, placed as the simulator placed the figure."""
    skel = skeleton(setup.figure.body)
    local = local_transforms(skel, joint_angles(skel, angles), root_at)
    return world_transforms(skel, local)[..., :3, 3]  # the solver's points are world points already


def delayed(x: np.ndarray, frames: float) -> np.ndarray:
    """(F, J, 3) positions `frames` later (linear between frames, held at the start): what a filter
    lagging by `frames` would show of them."""
    k = np.arange(len(x), dtype=np.float64)
    at = np.clip(k - frames, 0, len(x) - 1)
    flat = x.reshape(len(x), -1)
    return np.stack([np.interp(at, k, col) for col in flat.T], -1).reshape(x.shape)


def rms(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(error**2, axis=-1))))


Solved = tuple[LiveSolver, np.ndarray, np.ndarray]  # the solver, (F, S, 3) angles, (F, 3) root places


def run(solver: LiveSolver, codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame after frame, as the recorder's thread would with one frame a read."""
    angles, roots = [], []
    for frame in codes:
        angles.append(solver.step(frame).copy())
        roots.append(solver.root_at.copy())
    return np.array(angles), np.array(roots)


@pytest.fixture(scope="module")
def solved(setup: Setup) -> Solved:
    solver = setup.solver()
    return (solver, *run(solver, setup.codes))


def test_live_follows_the_truth_behind_by_the_filters_lag(setup: Setup, solved: Solved) -> None:
    """The walk (1.3 m/s) through the causal 6 Hz filter: the solved joints trail the truth by the
    filter's group delay (4.5 frames, 37 ms at 120 Hz), about 5 cm at walking speed. Against the
    truth delayed by that lag, the joints are within a few millimetres, as offline."""
    solver, angles, root_at = solved
    got, truth = joints(setup, angles, root_at)[SETTLED:], setup.truth.joints
    lag = solver.latency_frames
    assert 4.0 < lag < 5.0
    behind = rms(got - delayed(truth, lag)[SETTLED:])
    speed = np.sqrt(np.mean(np.sum(np.diff(truth, axis=0) ** 2, axis=-1))) * RATE  # m/s, over every joint
    plain = rms(got - truth[SETTLED:])
    print(f"\nlive vs truth: {1e3 * plain:.1f} mm RMS; vs the truth {lag:.2f} frames late: {1e3 * behind:.1f} mm; "
          f"the lag alone at {speed:.2f} m/s: {1e3 * speed * lag / RATE:.1f} mm")
    assert behind <= 0.010
    assert plain <= speed * lag / RATE + 0.010  # what the lag accounts for, and no more than a centimetre besides
    np.testing.assert_array_equal(hold_limits(angles, setup.figure.body)[0], angles)  # within the limits


@pytest.mark.parametrize("tracker", ["suit", "beltless"])
def test_live_agrees_with_the_offline_pipeline(setup: Setup, tracker: str) -> None:
    """The same steps, causal: the live joints are the offline ones, later by the filter's lag. The
    beltless suit derives its center hip from the hips, live as offline."""
    solver = setup.solver(tracker)
    angles, root_at = run(solver, setup.codes)
    offline = process(setup.codes, RATE, setup.trackers[tracker], setup.figure.body, setup.rig)
    want = delayed(joints(setup, offline.angles, offline.root_at), solver.latency_frames)[SETTLED:]
    apart = rms(joints(setup, angles, root_at)[SETTLED:] - want)
    print(f"\n{tracker}: live vs offline {solver.latency_frames:.2f} frames late: {1e3 * apart:.1f} mm RMS")
    assert apart <= 0.008


def test_live_under_occlusion_and_dropout_follows_what_the_cameras_see(setup: Setup) -> None:
    """A keyframed script the two cameras can see (docs/solving-takes.md, "What two cameras cannot see"),
    with the simulator's occlusion and 1% of its samples dropped: the live joints stay near the truth
    delayed by the filter's lag."""
    scene = setup.program.scene("gesturing")
    data, truth = simulate_frames(scene, "cy", RATE, occlusion=True, dropout=0.01, seed=4)
    codes, _, lost = regular(decode_all(data)[0])
    assert lost == 0 and len(codes) == len(truth.joints)
    solver = LiveSolver(setup.trackers["suit"], scene.figures[0].body, setup.rig)
    angles, root_at = run(solver, codes)
    skel = skeleton(scene.figures[0].body)
    got = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))[..., :3, 3]
    error = rms(got[SETTLED:] - delayed(truth.joints, solver.latency_frames)[SETTLED:])
    print(f"\nlive, occluded gesture: {1e3 * error:.1f} mm RMS against the truth, "
          f"{solver.latency_frames:.2f} frames late")
    assert np.isfinite(angles).all()
    assert error <= 0.015


def test_frames_solved_together_match_frames_solved_one_by_one(setup: Setup, solved: Solved) -> None:
    _, one, one_root = solved
    solver = setup.solver()
    parts = [solver.steps(setup.codes[k:k + 3]) for k in range(0, len(setup.codes), 3)]
    many, many_root = np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    apart = np.linalg.norm(joints(setup, many, many_root) - joints(setup, one, one_root), axis=-1)
    assert apart[SETTLED:].max() <= 0.002  # their groups use a pose up to 3 frames older
    assert solver.frames == len(setup.codes)


def hidden(codes: np.ndarray, ids: list[int], frames: slice) -> np.ndarray:
    out = codes.copy()
    out[frames, :, ids] = MISSING
    return out


def test_a_short_gap_holds_the_point_and_a_long_one_the_angles(setup: Setup, solved: Solved) -> None:
    body = setup.figure.body
    hand = body.index("left_hand")
    ids = [3 * g + k for g, name in enumerate(HUMAN_SEGMENTS) if name == "left_hand" for k in range(3)]
    solver = setup.solver()
    hold = solver.hold_frames
    assert hold == 24  # 0.2 s at 120 Hz
    start = 60
    codes = hidden(setup.codes, ids, slice(start, start + 2 * hold))
    points, angles = [], []
    for frame in codes:
        angles.append(solver.step(frame).copy())
        points.append(solver.points[hand].copy())
    points, angles = np.array(points), np.array(angles)
    np.testing.assert_array_equal(points[start:start + hold], np.repeat(points[start - 1:start], hold, 0))
    assert np.isnan(points[start + hold:start + 2 * hold]).all()
    held = angles[start + hold - 1:start + 2 * hold, hand]
    np.testing.assert_array_equal(held, np.repeat(held[:1], len(held), 0))  # the hand keeps its angles
    _, free, _ = solved
    assert np.abs(angles[start + 2 * hold + SETTLED:] - free[start + 2 * hold + SETTLED:]).max() < 0.05  # back


def test_everything_hidden_holds_the_pose_and_the_root(setup: Setup) -> None:
    solver = setup.solver()
    run(solver, setup.codes[:50])
    before = solver.root_at.copy()
    blind = np.full_like(setup.codes[0], MISSING)
    for _ in range(2 * solver.hold_frames):
        solver.step(blind)
    np.testing.assert_array_equal(solver.root_at, before)
    assert np.isfinite(solver.angles).all()


def test_settling_after_the_angles_are_out_changes_nothing(setup: Setup, solved: Solved) -> None:
    """`settle` (the next frame's LED offsets) run by the caller once the angles are out, as the live
    thread does, or left to the next `step`: the same angles, bit for bit."""
    _, lazy, lazy_root = solved
    solver = setup.solver()
    angles, roots = [], []
    for frame in setup.codes:
        angles.append(solver.step(frame).copy())
        roots.append(solver.root_at.copy())
        solver.settle()
        solver.settle()  # nothing left to do
    np.testing.assert_array_equal(np.array(angles), lazy)
    np.testing.assert_array_equal(np.array(roots), lazy_root)


def test_skipped_frames_are_frames_that_saw_nothing(setup: Setup) -> None:
    """Lost frames age the filter and the holds as the offline pipeline's empty frames do."""
    skipping, blind = setup.solver(), setup.solver()
    run(skipping, setup.codes[:40])
    skipping.skip(5)
    run(blind, hidden(setup.codes[:45], list(range(128)), slice(40, 45)))
    for frame in setup.codes[45:60]:
        np.testing.assert_allclose(skipping.step(frame), blind.step(frame), atol=1e-12)
        np.testing.assert_allclose(skipping.points, blind.points, atol=1e-12)


def test_the_live_thread_solves_every_frame_and_goes_on_past_lost_ones(setup: Setup) -> None:
    batch = decode_all(setup.data)[0]
    frames = batch.frames()
    reported: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    take = LiveTake(setup.solver(), on_solved=lambda *got: reported.append(got)).start()
    kept = [f for f in frames if not 40 <= f.number < 45]  # five frames lost on the line
    for k in range(0, len(kept), 3):
        take.feed(decode_all(b"".join(encode_frame(f) for f in kept[k:k + 3]))[0])
        time.sleep(0.001)
    take.stop(PATIENCE)
    assert take.solved + take.skipped == len(kept) and take.failed == 0
    numbers = np.concatenate([n for n, _, _ in reported])  # on_solved: every frame solved, in order, once
    assert len(numbers) == take.solved and (np.diff(numbers) > 0).all() and not np.isin(numbers, range(40, 45)).any()
    assert all(a.shape == (len(n), len(setup.figure.body.segments), 3) and r.shape == (len(n), 3)
               for n, a, r in reported)
    np.testing.assert_array_equal(reported[-1][1][-1], take.pose[0])
    assert take.pose is not None and take.pose[2] == frames[-1].number
    assert take.messages() == []
    assert re.match(r"live \d+\.\d Hz, \d+\.\d ms a frame, lag 4\.\d frames", take.status())


def test_a_failing_on_solved_hook_is_its_own_failure(setup: Setup) -> None:
    """The client's error is reported once as the hook's; every frame still counts as solved, and the
    pose is published."""
    def hook(*_: object) -> None:
        raise RuntimeError("client gone")

    take = LiveTake(setup.solver(), on_solved=hook).start()
    for k in range(0, 30, 3):
        take.feed(decode_all(setup.data[sum(frame_sizes(setup.data)[:k]):sum(frame_sizes(setup.data)[:k + 3])])[0])
        time.sleep(0.001)
    take.stop(PATIENCE)
    (message,) = take.messages()
    assert "the on_solved hook failed (RuntimeError: client gone)" in message
    assert take.solved + take.skipped == 30 and take.failed == 0
    assert take.pose is not None and take.pose[2] == 29


def test_a_failing_solve_is_reported_once_and_the_next_frames_are_solved(setup: Setup) -> None:
    batch = decode_all(setup.data)[0]
    take = LiveTake(setup.solver()).start()
    first = batch.frame(0)
    wide = Frame(first.number, first.time_us, first.cameras * 2)  # four cameras: the rig has two
    for _ in range(3):
        take.feed(decode_all(encode_frame(wide))[0])
        time.sleep(0.05)
    take.feed(decode_all(setup.data[:sum(frame_sizes(setup.data)[:10])])[0])
    take.stop(PATIENCE)
    (message,) = take.messages()
    assert "live solve failed" in message and "4 cameras, the rig 2" in message
    assert take.failed == 3 and take.solved + take.skipped == 10


# --- `marionette record --scene` over a pseudo-terminal ---------------------------------------------------

CLI = """
import argparse, sys
from marionette_lang.commands import record
parser = argparse.ArgumentParser()
record.arguments(parser.add_subparsers(dest="command").add_parser(record.NAME))
sys.exit(record.run(parser.parse_args(sys.argv[1:])))
"""


def wait_for(condition: object, what: str) -> None:
    end = time.monotonic() + PATIENCE
    while not condition():  # type: ignore[operator]
        assert time.monotonic() < end, f"gave up waiting for {what}"
        time.sleep(0.01)


def frames_in(out: Path) -> int:
    return len(read_mtake(out).frames) if out.exists() and out.stat().st_size > 0 else 0


def paced(master: int, data: bytes, rate: float) -> threading.Thread:
    """Write frame after frame at about `rate`, as the tracker would (no timing is asserted)."""

    def send() -> None:
        at = 0
        for size in frame_sizes(data):
            os.write(master, data[at:at + size])
            at += size
            time.sleep(1 / rate)

    writer = threading.Thread(target=send, daemon=True)
    writer.start()
    return writer


def test_record_with_a_scene_solves_live_and_loses_nothing(setup: Setup, pty_pair: tuple[int, str],
                                                           tmp_path: Path) -> None:
    master, port = pty_pair
    out = tmp_path / "take.mtake"
    args = [str(setup.file), "--port", port, "--tracker", "suit", "--out", str(out), "--scene", "walking"]
    child = subprocess.Popen([sys.executable, "-c", CLI, "record", *args], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(out.exists, "the port to open")
        writer = paced(master, setup.data, RATE)
        total = len(setup.codes)
        wait_for(lambda: frames_in(out) >= total, f"{total} frames in the take")
        writer.join(PATIENCE)
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=PATIENCE)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0, err
    take = read_mtake(out)
    assert take.raw == setup.data and take.events == [] and take.report.problem == ""  # every byte, as sent
    assert (take.header["scene"], take.header["figure"]) == ("walking", "ann")
    line = (r"occluded, live \d+\.\d Hz(, \d+\.\d ms a frame)?, lag 4\.\d frames(, \d+ skipped)?, scene frame -?\d+, "
            "stopped")
    assert re.search(line, err), err  # the status line's live part
    solved = re.search(r"live: (\d+) frames solved onto `ann` \((\d+) skipped to keep up, (\d+) failed\), "
                       r"(\d+\.\d) ms a frame", err)
    assert solved is not None, err
    print(f"\n{solved.group(0)}")
    assert int(solved[1]) + int(solved[2]) == total and int(solved[1]) > 0 and solved[3] == "0"


@pytest.mark.parametrize(("extra", "code", "message"), [
    (["--scene", "nowhere"], 1, "unknown scene `nowhere`"),
    (["--scene", "walking", "--figure", "bob2"], 1, "has no figure `bob2` of class human"),
    (["--preview"], 2, "--preview, --figure and --from need --scene NAME"),
    (["--scene", "walking", "--preview-dir", "shots"], 2, "--preview-dir needs --preview"),
    (["--scene", "walking", "--from", "41"], 1, "--from 41 is outside scene `walking`'s frames 0..40"),
    (["--scene", "walking", "--preview", "--preview-dir", "no/such/shots"], 1, "cannot make --preview-dir"),
])
def test_record_refuses_what_it_cannot_do_before_it_starts(setup: Setup, tmp_path: Path, extra: list[str],
                                                           code: int, message: str) -> None:
    out = tmp_path / "t.mtake"
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    done = subprocess.run([sys.executable, "-c", CLI, "record", str(setup.file), "--port", "loop://", "--tracker",
                           "suit", "--out", str(out), *extra], cwd=ROOT, capture_output=True, text=True, env=env,
                          timeout=PATIENCE)
    assert done.returncode == code and message in done.stderr, done.stderr
    assert not out.exists()


# --- the preview's plumbing, offscreen ---------------------------------------------------------------------


def test_the_performed_figure_moves_in_the_window_among_the_scenes_others(setup: Setup,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """No display here, so the window is offscreen and its timer is called by hand: what `record
    --preview` runs on the window's own timer."""
    pytest.importorskip("pyvista")
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # as preview.view.offscreen_plotter
    from dataclasses import replace

    from marionette_lang.preview.window import PreviewWindow
    from marionette_lang.runtime.evaluate import figure_sticks
    from marionette_lang.runtime.skinning import pose_points
    from marionette_lang.tracking.solving.live_preview import LiveFigure

    class Clock:
        now = 10.0

        def __call__(self) -> float:
            return self.now

    clock = Clock()
    figure = setup.figure
    window = PreviewWindow(replace(setup.scene, figures=setup.scene.figures[1:]), off_screen=True,
                           window_size=(320, 240), clock=clock, echo=False)
    try:
        take = LiveTake(setup.solver())
        done = threading.Event()
        live = LiveFigure(window, figure, take, done=done.is_set)
        assert [v.figure.name for v in window.figures] == ["bob"]
        assert not live.update()  # nothing solved yet
        angles, root_at = take.solver.steps(setup.codes[:20])
        take.pose = (angles[-1], root_at[-1], 19)
        assert live.update() and not live.update()  # moved once per new pose
        skel = skeleton(figure.body)
        world = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles[-1:]), root_at[-1:]),
                                 placement_matrix(figure.at, figure.facing))[0]
        ends, owner = figure_sticks(figure, skel)
        want = pose_points(ends.reshape(-1, 3), np.repeat(owner, 2), world)
        np.testing.assert_allclose(np.asarray(live.view.mesh.points), want, atol=1e-5)
        assert "ann: live, frame 19" in live.label.GetText(live.label.UpperRight)
        window.play()  # the scene's other figures play at its time meanwhile
        clock.now += 0.5
        assert window.tick() == setup.scene.start + 15
        take.pose = (np.zeros((2, 3)), root_at[-1], 20)  # a pose that cannot be drawn: reported once
        assert not live.update() and live.broken
        (message,) = take.messages()
        assert "live preview failed" in message
        take.pose = (angles[-1], root_at[-1], 21)
        assert not live.update()  # the window stays as it was; the recording is not its concern
        done.set()
        assert not live.update()  # asks the window's loop to end
    finally:
        window.close()


def test_with_preview_the_take_records_on_a_thread_until_the_window_closes(setup: Setup, pty_pair: tuple[int, str],
                                                                           tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """`record --preview`'s loop with a real (offscreen) window: the window's show() is where a user
    watches; here it waits for the take, fires the window's timer, and returns as a closed window does."""
    pytest.importorskip("pyvista")
    import io
    from dataclasses import replace

    from marionette_lang.commands.record import _previewed
    from marionette_lang.preview.window import PreviewWindow
    from marionette_lang.tracking.wire.record import record

    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    master, port = pty_pair
    out, status, stop = tmp_path / "take.mtake", io.StringIO(), threading.Event()
    window = PreviewWindow(replace(setup.scene, figures=setup.scene.figures[1:]), off_screen=True,
                           window_size=(320, 240), echo=False)
    take = LiveTake(setup.solver()).start()
    moved: list[bool] = []

    def watch() -> None:
        wait_for(out.exists, "the port to open")
        paced(master, setup.data, RATE).join(PATIENCE)
        wait_for(lambda: frames_in(out) >= len(setup.codes) and take.pose is not None, "the take and a pose")
        before = np.asarray(window.plotter.renderer.actors["ann/live"].mapper.dataset.points).copy()
        window.plotter.iren.interactor.InvokeEvent("TimerEvent")  # the window's timer: the figure takes the pose
        after = np.asarray(window.plotter.renderer.actors["ann/live"].mapper.dataset.points)
        moved.append(bool(np.abs(after - before).max() > 0.01))

    monkeypatch.setattr(window, "show", watch)
    try:
        summary = _previewed(window, setup.figure, take, None, lambda: record(
            port, out, "suit", stop=stop, on_frames=take.feed, live=take, status=status), stop)
    finally:
        take.stop(PATIENCE)
    assert stop.is_set() and moved == [True]  # the window closed: the take ended
    assert summary.stats.frames == len(setup.codes) and read_mtake(out).raw == setup.data
    assert "live " in status.getvalue() and take.failed == 0
