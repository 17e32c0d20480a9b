"""Performing in context, in sync (issue 16, item 2): `marionette record --scene --preview` with no
display, fed by `marionette simulate` over real pseudo-terminals while the scene's other figure plays,
then compiled with no `offset`: UsdSkel's joints against the simulator's truth shifted by the start
frame the take's header recorded. The headless preview's frames are read back with OpenImageIO, the
count-in is checked on the terminal and in an offscreen window, and the header's rules on their own."""

from __future__ import annotations

import itertools
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from test_enactment import TRACKER, _wait, make_project, marionette, record_simulated, usd_joints

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.tracking import RECORDINGS
from marionette_lang.tracking.wire.mtake import MtakeError, MtakeWriter, read_mtake
from marionette_lang.tracking.wire.sync import SceneClock, recorded_at

COUNT_IN = 1.0  # seconds: 30 scene frames, 120 take frames
FPS, RATE = 30, 120
MOTION = """marionette 1
use std.human

pose reach for human {
  left_arm      x 40deg  y -60deg
  left_forearm  y -70deg  z 30deg
  right_arm     x -20deg y -30deg
  spine_lumbar  y -10deg
  head          z 20deg
}

pose wave for human {
  right_arm x -60deg
  right_forearm y -50deg
}

script act for human {
  fps 30
  interpolate bspline
  key rest  then 29
  key reach then 29
  key rest  then 29
  key reach then 29
  key rest
}

script waving for human {
  fps 30
  key rest then 15
  key wave then 15
  key rest
}

scene acting {
  fps 30
  frames 0..119
  figure wendy : female_50 { play act from 0 }
}
"""
# While recording, wendy stands at rest: the take is what plays on her once it exists.
STAGE = """
scene played {{
  fps 30
  frames 0..89
  figure lead : male_50 {{
    at 0m 1.5m 0m
    play waving from 0
  }}
  figure wendy : female_50 {{ {wendy} }}
}}
"""
ELSEWHERE = """
scene elsewhere {
  fps 30
  frames 0..89
  figure wendy : female_50 { take "wendy.mtake" via suit }
}

scene by_hand {
  fps 30
  frames 0..89
  figure wendy : female_50 { take "wendy.mtake" via suit offset 0 }
}
"""


def headless() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "DISPLAY"}


class Session:
    """One in-context take: the project, the take, the truth, the recorder's stderr, the preview frames."""

    def __init__(self, root: Path) -> None:
        self.root = make_project(root, MOTION + STAGE.format(wendy="") + TRACKER)
        self.take, self.truth, self.shots = root / "wendy.mtake", root / "wendy.truth.npz", root / "shots"
        self.stderr = record_simulated(
            root, self.take, ["--tracker", "suit", "--scene", "played", "--figure", "wendy", "--count-in",
                              f"{COUNT_IN:g}", "--preview", "--preview-dir", self.shots.name],
            ["--scene", "acting", "--figure", "wendy", "--rate", "120Hz", "--noise", "0.5", "--truth", self.truth.name],
            self.truth, env=headless(),
            also=lambda: _wait(lambda: len(list(self.shots.glob("frame.*.png"))) >= 3, "preview frames"))
        self.sent = len(np.load(self.truth)["time"])
        # The take exists now: wendy plays it, with no offset written.
        (root / "scenes.mar").write_text(MOTION + STAGE.format(wendy='take "wendy.mtake" via suit') + ELSEWHERE
                                         + TRACKER)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Session:
    return Session(tmp_path_factory.mktemp("in_context"))


def test_the_header_records_the_scene_the_figure_and_the_start_frame(session: Session) -> None:
    take = read_mtake(session.take)
    assert take.report.problem == "" and len(take.frames) == session.sent  # recording happened, every frame
    sync = take.header["sync"]
    assert (take.header["scene"], take.header["figure"]) == ("played", "wendy")
    assert sync == {"version": 1, "scene": "played", "figure": "wendy", "first_frame": -30, "fps": 30.0,
                    "rate": 120.0, "count_in": 1.0, "from": 0}
    at, warning = recorded_at(take.header, "t")
    assert at is not None and (at.scene, at.figure, at.frame, at.fps, warning) == ("played", "wendy", -30, 30.0, "")


def test_the_count_in_is_on_the_terminal(session: Session) -> None:
    err = session.stderr
    lines = ["the count-in (1 s) starts with the tracker's first frame",
             "take's first frame: scene `played` frame -30, count-in 1 s to frame 0", "count-in 1",
             "recording `wendy` in scene `played` from frame 0", "preview: "]
    at = [err.find(line) for line in lines]
    assert -1 not in at and at == sorted(at), err  # each once, in this order
    assert "the preview is rendered offscreen, 2 frames a second" in err


def test_compiled_with_no_offset_the_take_lines_up_with_the_truth(session: Session) -> None:
    compiled = marionette("compile", "scenes.mar", "--scene", "played", "-o", "played.usda", cwd=session.root)
    assert compiled.returncode == 0, compiled.stdout + compiled.stderr
    truth = dict(np.load(session.truth))
    usd = usd_joints(session.root / "played.usda", list(truth["joint_paths"]))
    first_number = int(read_mtake(session.take).frames.number[0])  # the simulator numbers frames 0, 1, ...
    # Scene frame f shows take frame (f + 30) * 4: truth frame first_number + (f + 30) * 4.
    frames = [f for f in range(len(usd)) if first_number + (f + 30 + 3) * 4 < len(truth["joints"])]

    def rms(shift: int) -> float:
        at = [first_number + (f + 30 + shift) * 4 for f in frames]
        return float(np.sqrt(np.mean(np.sum((usd[frames] - truth["joints"][at]) ** 2, axis=-1))))

    error = {shift: rms(shift) for shift in range(-3, 4)}
    print("\njoint position RMS against the truth shifted by s scene frames: "
          + ", ".join(f"{s:+d}: {1000 * e:.1f} mm" for s, e in error.items()))
    assert len(frames) >= 60
    assert min(error, key=error.get) in (-1, 0, 1)  # lined up within one frame
    assert error[0] <= 0.005 and error[0] < min(error[-1], error[1]) / 4  # a frame either way shows


def test_the_headless_preview_wrote_frames_in_step_with_the_take(session: Session) -> None:
    shots = sorted(session.shots.glob("frame.*.png"))
    assert len(shots) >= 3
    seen: list[tuple[int, int]] = []
    pixels = []
    for shot in shots:
        image = oiio.ImageInput.open(str(shot))
        assert image is not None, oiio.geterror()
        try:
            spec = image.spec()
            assert (spec.width, spec.height, spec.nchannels) == (480, 360, 3)
            k, frame = int(spec.getattribute("marionette:take_frame")), int(spec.getattribute("marionette:scene_frame"))
            assert spec.getattribute("marionette:scene") == "played"
            pixels.append(image.read_image(oiio.UINT8))
        finally:
            image.close()
        assert shot.name == f"frame.{k:06d}.png"
        seen.append((k, frame))
        assert frame == min(max(math.floor(-30 + k * FPS / RATE + 1e-9), 0), 89)  # the take's clock, not the window's
    assert [k for k, _ in seen] == sorted({k for k, _ in seen})
    assert len({f for _, f in seen}) >= 3  # the scene moved on with the take
    assert any(np.abs(a.astype(int) - b).max() > 0 for a, b in itertools.pairwise(pixels))


def test_another_scene_or_figure_plays_from_frame_0_with_a_warning(session: Session) -> None:
    diags = Diagnostics()
    program = compile_path(session.root / "scenes.mar", diags, recordings=RECORDINGS)
    assert program is not None, [diags.render(d) for d in diags.items]
    (warning,) = [d for d in diags.items if d.code == "W129"]
    assert "performed as figure `wendy` of scene `played`, not `wendy` of `elsewhere`" in warning.message
    samples = {s.name: s.figures[-1].clips[0] for s in program.scenes if s.name in ("played", "elsewhere", "by_hand")}
    total = len(read_mtake(session.take).frames)
    assert (samples["played"].start, len(samples["played"].angles)) == (0, total - 120)  # the count-in skipped
    assert (samples["elsewhere"].start, len(samples["elsewhere"].angles)) == (0, total)
    assert (samples["by_hand"].start, len(samples["by_hand"].angles)) == (0, total)  # an explicit offset wins
    np.testing.assert_array_equal(samples["by_hand"].angles[120:], samples["played"].angles)


# --- the clock and the header on their own -------------------------------------------------------------


def test_the_clock_follows_frame_numbers_and_counts_in() -> None:
    clock = SceneClock("s", "ann", 12, 30.0, 120.0, 0.5)
    assert clock.first == -3 and clock.frame is None and clock.counting == 0.5 and clock.messages() == []
    clock.feed(np.array([(1 << 32) - 2, (1 << 32) - 1]))  # the 32-bit counter about to wrap
    assert clock.take_frame == 1 and clock.frame == -3 + 0.25
    assert clock.messages() == ["take's first frame: scene `s` frame -3, count-in 0.5 s to frame 12", "count-in 1"]
    clock.feed(np.array([58]))  # wrapped: 60 frames after the first
    assert clock.take_frame == 60 and clock.frame == 12.0 and clock.counting == 0.0
    assert clock.messages() == ["recording `ann` in scene `s` from frame 12"]
    clock.feed(np.array([50]))  # an older number does not turn the scene back
    assert clock.take_frame == 60


@pytest.mark.parametrize(("sync", "problem"), [
    ({"version": 1, "scene": "s"}, "sync 'figure' is missing or of the wrong type"),
    ({"version": 1, "scene": "s", "figure": "f", "first_frame": 1.5, "fps": 30, "rate": 120, "count_in": 3,
      "from": 0}, "sync 'first_frame' is missing"),
    ({"version": 1, "scene": "s", "figure": "f", "first_frame": 1, "fps": 0, "rate": 120, "count_in": 3,
      "from": 0}, "damaged"),
])
def test_a_damaged_sync_is_an_error_and_a_later_version_a_warning(tmp_path: Path, sync: dict, problem: str) -> None:
    with pytest.raises(MtakeError, match=problem):
        recorded_at({"sync": sync}, "t")
    assert recorded_at({}, "t") == (None, "")  # a take from before: no place, no word
    at, warning = recorded_at({"sync": {"version": 2, "whatever": []}}, "t")
    assert at is None and "version 2" in warning and "plays from frame 0" in warning
    path = tmp_path / "x.mtake"
    with MtakeWriter(path, {"sync": "not an object"}):
        pass
    with pytest.raises(MtakeError, match="'sync' is"):
        read_mtake(path)


# --- the window's count-in, offscreen --------------------------------------------------------------------


def test_the_window_follows_the_take_and_shows_the_count_in(session: Session, monkeypatch: pytest.MonkeyPatch) -> None:
    """What `record --preview` runs on a display's timer, in an offscreen window driven by hand."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    from marionette_lang.preview.window import PreviewWindow
    from marionette_lang.tracking.solving.in_context import InContext

    program = compile_path(session.root / "scenes.mar", Diagnostics(), recordings=RECORDINGS)
    assert program is not None
    scene = program.scene("played")
    window = PreviewWindow(replace(scene, figures=scene.figures[:1]), off_screen=True, window_size=(320, 240),
                           echo=False)
    try:
        clock = SceneClock("played", "wendy", 10, 30.0, 120.0, 1.0)
        context = InContext(window, clock)
        assert context.update() and context.caption() == "waiting for the tracker"
        clock.feed(np.array([500]))
        assert context.update() and context.caption() == "1" and window.frame == 0  # pre-roll before frame 0
        assert context.text.GetText(context.text.UpperEdge) == "1"
        clock.feed(np.array([500 + 4 * 25]))
        context.update()
        assert window.frame == 5 and context.caption() == "1"  # the pre-roll plays the scene's frames
        window.set_frame(40)  # a scrub: undone at the next event
        window.play()  # the window's own clock is stopped: the take's runs the scene
        clock.feed(np.array([500 + 4 * 45]))
        assert context.update() and window.frame == 25 and not window.playing  # -20 + 45
        assert "following the take" in window.status and "paused" not in window.status
        assert context.caption() == "REC wendy"
        assert context.rec.GetText(context.rec.LowerRight) == "REC wendy"
        assert context.text.GetText(context.text.UpperEdge) == ""  # the count-in's large type is gone
        clock.feed(np.array([500 + 4 * 500]))
        context.update()
        assert window.frame == scene.end  # past the end: held there
    finally:
        window.close()
