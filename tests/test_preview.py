"""`marionette preview`: the window driven offscreen (real PyVista, no mocks) and a --watch reload."""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import build_parser, main
from marionette_lang.commands.options import load_scene
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.runtime.evaluate import figure_cloud, figure_sticks, pose_figure
from marionette_lang.runtime.skinning import pose_points

pv = pytest.importorskip("pyvista")
pytest.importorskip("watchfiles")

from marionette_lang.preview.window import PreviewWindow, open_preview  # noqa: E402

SCENE = """\
marionette 1
use std.human

pose reach for human {{
  left_arm      x 10deg  y {angle}deg
  left_forearm  y -60deg
}}

script reach for human {{
  fps 24
  key rest   then 11
  key reach  then 11
  key rest
}}

scene test {{
  fps 24
  frames 0..{end}
  figure ann : female_50 {{
    at 0m 0m 0m
    play reach from 0
    style stick {{ }}
  }}
  figure bob : male_50 {{
    at 0m 1.2m 0m
    play reach from 0
    style cloud {{ points 3000 seed 3 }}
  }}
  camera main {{ globe lon 30deg lat 15deg radius 5m }}
}}
"""

BROKEN = SCENE.replace("left_forearm  y -60deg", "left_forearm  y -60deg  wobble 3deg")


def write(path: Path, angle: float = -40, end: int = 24, text: str = SCENE) -> Path:
    path.write_text(text.format(angle=angle, end=end), encoding="utf-8")
    return path


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def expected_points(path: Path, figure: str, frame: int) -> np.ndarray:
    """The runtime's posed points of one figure at one scene frame, computed without view.py."""
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, diags.items
    scene = program.scene("test")
    fig = next(f for f in scene.figures if f.name == figure)
    posed = pose_figure(fig, np.array([float(frame)]))
    world = (posed.placement @ posed.transforms)[0]
    if fig.styles.default == "cloud":
        cloud, owner = figure_cloud(fig, posed.skel)
        return pose_points(cloud.local, owner, world)
    ends, joints = figure_sticks(fig, posed.skel)
    return pose_points(ends.reshape(-1, 3), np.repeat(joints, 2), world)


def mesh_points(window: PreviewWindow, figure: str) -> np.ndarray:
    view = next(v for v in window.figures if v.figure.name == figure)
    return np.asarray(view.mesh.points)


def labels_shown(window: PreviewWindow) -> bool:
    return any(name.startswith("joint-labels") for name in window.plotter.renderer.actors)


def open_window(path: Path, *, watch: bool = False, clock: Clock | None = None) -> PreviewWindow:
    args = build_parser().parse_args(["preview", str(path), *(["--watch"] if watch else [])])
    window, diags = open_preview(args.file, partial(load_scene, args), watch=args.watch, off_screen=True, echo=False,
                                 window_size=(480, 360), **({"clock": clock} if clock else {}))
    assert window is not None, [diags.render(d) for d in diags.items]
    return window


@pytest.fixture
def scene_file(tmp_path: Path) -> Path:
    return write(tmp_path / "scene.mar")


def test_frames_pose_the_runtime_points_and_change_the_picture(scene_file: Path) -> None:
    window = open_window(scene_file)
    try:
        assert {v.figure.name: v.style for v in window.figures} == {"ann": "stick", "bob": "cloud"}
        shots = {}
        for frame in (0, 6, 12, 24):
            assert window.set_frame(frame) == frame
            assert window.frame == frame
            assert f"frame {frame} " in window.status and "test" in window.status
            assert window._slider.GetRepresentation().GetValue() == frame
            for name in ("ann", "bob"):
                np.testing.assert_allclose(mesh_points(window, name), expected_points(scene_file, name, frame),
                                           atol=1e-6)
            shots[frame] = window.screenshot().astype(np.int16)[30:300]  # below the status, above the slider
        assert shots[0].shape == (270, 480, 3)
        assert np.abs(shots[0] - shots[12]).sum() > 0  # the arm moved
        assert np.abs(shots[6] - shots[12]).sum() > 0
        assert np.array_equal(shots[0], shots[24])  # the script ends at rest, where it began
        assert window.set_frame(99) == 24 and window.set_frame(-5) == 0  # clamped to the scene
    finally:
        window.close()


def test_play_pause_follows_the_scene_fps(scene_file: Path) -> None:
    clock = Clock()
    window = open_window(scene_file, clock=clock)
    try:
        assert window.scene.fps == 24
        assert window.toggle_play() is True
        assert window._play_button.GetRepresentation().GetState() == 1
        assert window.tick() == 0
        clock.now += 0.25
        assert window.tick() == 6  # 0.25 s at 24 fps
        np.testing.assert_allclose(mesh_points(window, "ann"), expected_points(scene_file, "ann", 6), atol=1e-6)
        clock.now += 0.25
        assert window.tick() == 12
        clock.now += 0.5 + 2 / 24
        assert window.tick() == 1  # 26 frames on from 0 loops over the 25 frames 0..24
        assert window.toggle_play() is False
        assert window._play_button.GetRepresentation().GetState() == 0
        clock.now += 1.0
        assert window.tick() == 1  # paused: the clock moves, the frame does not
        # The window's repeating timer drives tick(): fire the VTK timer event as the interactor would.
        window.toggle_play()
        clock.now += 3 / 24
        window.plotter.iren.interactor.InvokeEvent("TimerEvent")
        assert window.frame == 4
        # Moving the slider (as a drag does) pauses and shows that frame.
        window._slider.GetRepresentation().SetValue(17.2)
        window._slider.InvokeEvent("InteractionEvent")
        assert window.frame == 17 and not window.playing
    finally:
        window.close()


def test_joint_labels_toggle(scene_file: Path) -> None:
    window = open_window(scene_file)
    try:
        window.set_frame(12)
        plain = window.screenshot().astype(np.int16)
        assert window.toggle_labels() is True
        assert labels_shown(window)
        labelled = window.screenshot().astype(np.int16)
        assert np.abs(plain - labelled).sum() > 0
        window.set_frame(6)  # labels follow the frame
        assert labels_shown(window)
        assert window.toggle_labels() is False
        assert not labels_shown(window)
    finally:
        window.close()


def press(window: PreviewWindow, key: str) -> None:
    """A key press as the interactor delivers it."""
    interactor = window.plotter.iren.interactor
    interactor.SetKeySym(key)
    interactor.InvokeEvent("KeyPressEvent")


def test_keys(scene_file: Path) -> None:
    clock = Clock()
    window = open_window(scene_file, clock=clock)
    try:
        press(window, "Right")
        press(window, "Right")
        assert window.frame == 2
        press(window, "Left")
        assert window.frame == 1
        press(window, "End")
        assert window.frame == 24
        press(window, "Home")
        assert window.frame == 0
        press(window, "space")
        assert window.playing
        press(window, "space")
        assert not window.playing
        press(window, "n")
        assert window.labels and labels_shown(window)
        window.plotter.camera.position = (9.0, 9.0, 9.0)
        press(window, "c")
        eye, _, _ = window.view.camera_placement()
        np.testing.assert_allclose(window.plotter.camera.position, eye, atol=1e-9)
    finally:
        window.close()


def wait_for_reload(window: PreviewWindow, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if window.apply_pending_reload():
            return
        time.sleep(0.05)
    raise AssertionError(f"no reload queued within {timeout} s (watcher saw {window.watcher.changes} changes)")


def test_watch_reloads_keeping_camera_and_frame_and_shows_diagnostics(scene_file: Path) -> None:
    window = open_window(scene_file, watch=True)
    try:
        assert window.watcher is not None
        assert scene_file.resolve() in window.watcher.files
        assert any(p.name == "human.mar" for p in window.watcher.files)  # `use std.human` is watched too
        assert window.watcher.ready.wait(10)
        window.set_frame(12)
        camera = window.plotter.camera
        camera.position = (3.0, -4.0, 2.5)  # the user has moved the camera away from the scene's
        camera.focal_point = (0.0, 0.5, 1.0)
        kept = camera.position
        before = {name: mesh_points(window, name).copy() for name in ("ann", "bob")}

        write(scene_file, angle=-80)  # save a change to the pose
        wait_for_reload(window)
        assert window.frame == 12
        np.testing.assert_allclose(window.plotter.camera.position, kept, atol=1e-9)
        assert window.diagnostics_text == ""
        for name in ("ann", "bob"):
            after = mesh_points(window, name)
            assert not np.allclose(after, before[name])
            np.testing.assert_allclose(after, expected_points(scene_file, name, 12), atol=1e-6)
        good = {name: mesh_points(window, name).copy() for name in ("ann", "bob")}

        write(scene_file, angle=-80, text=BROKEN)  # a save that does not compile
        wait_for_reload(window)
        assert "error[E" in window.diagnostics_text
        assert "wobble" in window.diagnostics_text
        assert "error[E" in window.diagnostics
        assert "errors" in window.status
        for name in ("ann", "bob"):  # the old figures stay up, still animating
            np.testing.assert_array_equal(mesh_points(window, name), good[name])
        window.set_frame(6)
        last_good = write(scene_file.with_name("last_good.mar"), angle=-80)  # not watched: no reload
        np.testing.assert_allclose(mesh_points(window, "ann"), expected_points(last_good, "ann", 6), atol=1e-6)

        write(scene_file, angle=-80, end=8)  # fixed (and shorter; frame 6 still exists)
        wait_for_reload(window)
        assert window.diagnostics_text == "" and window.diagnostics == ""
        assert "errors" not in window.status
        assert window.frame == 6
        assert window.scene.end == 8
        np.testing.assert_allclose(window.plotter.camera.position, kept, atol=1e-9)
        assert window.watcher.alive
    finally:
        window.close()
    assert not window.watcher.alive


def test_reload_clamps_the_frame_and_drops_removed_figures(tmp_path: Path) -> None:
    path = write(tmp_path / "scene.mar")
    window = open_window(path)
    try:
        window.set_frame(20)
        window.toggle_labels()
        names = set(window.plotter.renderer.actors)
        assert any(name.startswith("bob/") for name in names)
        one = SCENE.replace("  figure bob : male_50 {{\n    at 0m 1.2m 0m\n    play reach from 0\n"
                            "    style cloud {{ points 3000 seed 3 }}\n  }}\n", "")
        write(path, end=10, text=one)
        assert window.reload() is True
        assert window.frame == 10  # clamped to the new last frame
        assert [v.figure.name for v in window.figures] == ["ann"]
        assert not any(name.startswith("bob/") for name in window.plotter.renderer.actors)
        assert labels_shown(window)  # labels stay on
        assert window._slider.GetRepresentation().GetMaximumValue() == 10
        np.testing.assert_allclose(mesh_points(window, "ann"), expected_points(path, "ann", 10), atol=1e-6)
    finally:
        window.close()


def test_no_display_is_a_clear_error(scene_file: Path, monkeypatch: pytest.MonkeyPatch,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    assert main(["preview", str(scene_file)]) == 2
    err = capsys.readouterr().err
    assert "no display" in err and "marionette render" in err


def test_unreachable_display_is_a_clear_error(scene_file: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("DISPLAY", ":987")  # set, but no X server answers: VTK falls back offscreen
    assert main(["preview", str(scene_file), "--watch"]) == 2
    assert "cannot open a window" in capsys.readouterr().err


def test_input_errors_exit_1(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("DISPLAY", ":987")
    path = write(tmp_path / "bad.mar", text=BROKEN)
    assert main(["preview", str(path), "--watch"]) == 1
    assert "error[E" in capsys.readouterr().err
