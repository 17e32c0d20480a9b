"""`take "FILE.mtake" via TRACKER [offset N] [from M]` (issue 5): a suit recording played on a figure.

The processing pipeline (tracking.solving.pipeline) is replaced here by a stand-in returning known angles,
so these tests pin what the compiler does around it: the interface it calls, resampling from the
take's rate to the scene's, the sync offset, warnings and errors. The error paths that never reach
the pipeline are also fixtures in tests/fixtures/errors/tracked_take_errors.mar.
"""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import Body, Figure, RecordingError, Samples, Tracker
from marionette_lang.core.take import Take, save_take
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.inbetween import sample_figure, sample_samples
from marionette_lang.tracking import RECORDINGS

ISSUE = """use std.human
tracker suit for human {{
  calibration "calib/rig.json"
  rate 120Hz
  filter lowpass 6Hz
  led 1 2 3 -> left_forearm
  derive center_hip = mid(left_hip, right_hip)
}}
scene take_two {{
  fps {fps}
  {frames}
  figure bob : {cls} {{ take "{take}"{rest} }}
}}
"""


class PipelineError(RecordingError):
    """The stand-in's own error class, as the real module defines its own."""


@dataclass
class FakePipeline:
    """`tracking.solving.pipeline` with `process_take` returning `angles` at `rate` Hz, or raising `error`."""

    angles: np.ndarray
    root_at: np.ndarray
    rate: float
    warnings: tuple[str, ...] = ()
    error: str | None = None
    calls: list[tuple[Path, Tracker, Body]] = field(default_factory=list)

    def process_take(self, path: Path, tracker: Tracker, body: Body) -> types.SimpleNamespace:
        self.calls.append((path, tracker, body))
        if self.error is not None:
            raise PipelineError(self.error)
        return types.SimpleNamespace(angles=self.angles, root_at=self.root_at, rate=self.rate,
                                     warnings=self.warnings)


def human(tmp_path: Path, cls: str = "human") -> Body:
    src = tmp_path / "body.mar"
    src.write_text(f"use std.human\nclass robot : human {{ segment tail parent left_hip length 5cm }}\n"
                   f"scene b {{ frames 0..0; figure f : {cls} {{}} }}\n")
    program = compile_path(src, Diagnostics(), recordings=RECORDINGS)
    assert program is not None
    return program.scene("b").figures[0].body


def motion(body: Body, frames: int, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Angles (within the limits) and root translations that change on every sample."""
    rng = np.random.default_rng(seed)
    rest = np.array([s.rest for s in body.segments])
    angles = hold_limits(rest + rng.uniform(-0.2, 0.2, (frames, len(body.segments), 3)), body)[0]
    return angles, np.array(body.root_at) + rng.uniform(-0.1, 0.1, (frames, 3))


@pytest.fixture
def pipeline(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> FakePipeline:
    angles, root_at = motion(human(tmp_path), 121)
    fake = FakePipeline(angles, root_at, 120.0)
    module = types.ModuleType("marionette_lang.tracking.solving.pipeline")
    module.PipelineError = PipelineError  # type: ignore[attr-defined]
    module.process_take = fake.process_take  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, module.__name__, module)
    return fake


def compile_take(tmp_path: Path, rest: str = " via suit", take: str = "takes/bob.mtake", fps: float = 30,
                 frames: str = "", cls: str = "human") -> tuple[Figure | None, Diagnostics]:
    src = tmp_path / "scene.mar"
    src.write_text(ISSUE.format(fps=fps, frames=frames, take=take, rest=rest, cls=cls))
    diags = Diagnostics()
    program = compile_path(src, diags, recordings=RECORDINGS)
    return (None if program is None else program.scene("take_two").figures[0]), diags


def codes(diags: Diagnostics) -> list[str]:
    return [d.code for d in diags.items]


def test_a_120hz_take_plays_at_30fps_by_resampling(tmp_path: Path, pipeline: FakePipeline) -> None:
    figure, diags = compile_take(tmp_path)
    assert figure is not None and not diags.items, [diags.render(d) for d in diags.items]
    (take,) = figure.clips
    assert isinstance(take, Samples) and (take.source, take.label, take.start, take.rate) == (
        "take", "takes/bob.mtake", 0, 4.0)  # 120 samples per second over 30 frames per second
    # 121 samples at 120 Hz last one second: 30 scene frames
    program = compile_path(tmp_path / "scene.mar", Diagnostics(), recordings=RECORDINGS)
    assert program.scene("take_two").end == 30  # type: ignore[union-attr]
    frames = np.array([0.0, 1.0, 7.0, 30.0, 0.125, 12.5])
    angles, root = sample_figure(figure, frames)
    # scene frame f shows the take at f / 30 s, which is sample 4 f; between samples, linearly
    want = np.array([pipeline.angles[i] for i in (0, 4, 28, 120)])
    np.testing.assert_allclose(angles[:4], want, atol=1e-12)
    np.testing.assert_allclose(angles[4], (pipeline.angles[0] + pipeline.angles[1]) / 2, atol=1e-12)
    np.testing.assert_allclose(angles[5], pipeline.angles[50], atol=1e-12)
    np.testing.assert_allclose(root[3], pipeline.root_at[120], atol=1e-12)


def test_samples_rate_is_samples_per_scene_frame() -> None:
    """The runtime's own sampling: t = (frame - start) * rate, linear between samples, held at the ends."""
    t = np.arange(9, dtype=np.float64) / 120.0  # 9 samples at 120 Hz of a ramp in time
    angles = np.broadcast_to(t[:, None, None], (9, 2, 3)).copy()
    samples = Samples("take", "ramp", 0, 120.0 / 30.0, angles, np.zeros((9, 3)), Span("x", 1, 1, 1, 2))
    frames = np.array([0.0, 0.5, 1.0, 1.75, 2.0, 3.0])
    got, _ = sample_samples(samples, (frames - samples.start) * samples.rate)
    np.testing.assert_allclose(got[:, 0, 0], np.minimum(frames / 30.0, 8 / 120.0), atol=1e-15)


def test_the_pipeline_gets_the_recording_the_tracker_and_the_body(tmp_path: Path, pipeline: FakePipeline) -> None:
    figure, diags = compile_take(tmp_path)
    assert figure is not None, diags.items
    ((path, tracker, body),) = pipeline.calls
    assert path == tmp_path / "takes/bob.mtake"  # relative to the scene's file
    assert (tracker.name, tracker.calibration, tracker.path, tracker.rate) == (
        "suit", "calib/rig.json", str(tmp_path / "scene.mar"), 120.0)
    assert body is figure.body


def test_a_class_extending_the_trackers_gets_its_bindings_by_name(tmp_path: Path, pipeline: FakePipeline) -> None:
    robot = human(tmp_path, "robot")
    pipeline.angles, pipeline.root_at = motion(robot, 10)
    src = tmp_path / "scene.mar"
    src.write_text(ISSUE.format(fps=30, frames="", take="bob.mtake", rest=" via suit", cls="robot")
                   .replace("use std.human\n", "use std.human\nclass robot : human { segment tail parent left_hip "
                            "length 5cm }\n"))
    diags = Diagnostics()
    assert compile_path(src, diags, recordings=RECORDINGS) is not None, [diags.render(d) for d in diags.items]
    ((_, tracker, body),) = pipeline.calls
    plain = human(tmp_path)
    assert body.index("left_forearm") != plain.index("left_forearm")  # the tail moved the segments after it
    assert [body.names[g.segment] for g in tracker.groups] == ["left_forearm"]
    (center,) = tracker.derived
    assert [body.names[i] for i in (center.segment, *center.args)] == ["center_hip", "left_hip", "right_hip"]


def test_offset_skips_the_recordings_first_frames(tmp_path: Path, pipeline: FakePipeline) -> None:
    figure, diags = compile_take(tmp_path, " via suit offset 12 from 10")
    assert figure is not None and not diags.items, diags.items
    (take,) = figure.clips
    assert isinstance(take, Samples) and take.start == 10
    assert len(take.angles) == 121 - 48  # 12 frames at 30 fps are 0.4 s: 48 samples at 120 Hz
    angles, _ = sample_figure(figure, np.array([10.0, 11.0, 28.0]))
    np.testing.assert_allclose(angles, pipeline.angles[[48, 52, 120]], atol=1e-12)


def test_an_offset_between_samples_is_rounded_to_the_nearest_sample(tmp_path: Path, pipeline: FakePipeline) -> None:
    pipeline.rate = 100.0
    for offset, skip in (("1", 3), ("2", 7)):  # 1/30 s is 3.33 samples at 100 Hz, 2/30 s 6.67
        figure, diags = compile_take(tmp_path, f" via suit offset {offset}")
        assert figure is not None and not diags.items, diags.items
        (take,) = figure.clips
        assert isinstance(take, Samples) and take.rate == pytest.approx(100 / 30)
        angles, root = sample_figure(figure, np.array([0.0, 3.0]))  # frame 3 is 10 samples on
        np.testing.assert_allclose(angles, pipeline.angles[[skip, skip + 10]], atol=1e-12)
        np.testing.assert_allclose(root, pipeline.root_at[[skip, skip + 10]], atol=1e-12)


def test_an_offset_past_the_end_is_an_error(tmp_path: Path, pipeline: FakePipeline) -> None:
    figure, diags = compile_take(tmp_path, " via suit offset 30")  # the last sample: allowed
    assert figure is not None and len(figure.clips[0].angles) == 1  # type: ignore[union-attr]
    figure, diags = compile_take(tmp_path, " via suit offset 31")
    assert figure is None and codes(diags) == ["E124"]
    (error,) = diags.items
    assert error.message == "take `takes/bob.mtake`: offset 31 skips 1.03333s, past its end at 1s"
    assert error.hint == "an offset of at most 30 fits"
    assert error.span is not None and (error.span.line, error.span.col) == (12, 56)


def test_pipeline_warnings_and_errors_are_located_at_the_take(tmp_path: Path, pipeline: FakePipeline) -> None:
    pipeline.warnings = ("12 of 121 frames were held to the joint limits",)
    figure, diags = compile_take(tmp_path)
    assert figure is not None and codes(diags) == ["W122"]
    (warning,) = diags.items
    assert warning.message == "take `takes/bob.mtake` via suit: 12 of 121 frames were held to the joint limits"
    assert warning.span is not None and (warning.span.line, warning.span.col) == (12, 29)
    pipeline.error = "takes/bob.mtake: not a .mtake file (no 'MTAKE' magic)"
    figure, diags = compile_take(tmp_path)
    assert figure is None and codes(diags) == ["E126"]
    assert diags.items[0].message == ("take `takes/bob.mtake` via suit: takes/bob.mtake: not a .mtake file "
                                      "(no 'MTAKE' magic)")


def test_limits_and_gaps_are_checked_as_for_any_take(tmp_path: Path, pipeline: FakePipeline) -> None:
    pipeline.angles = pipeline.angles.copy()
    pipeline.angles[5:7, 3, 0] = np.nan
    figure, diags = compile_take(tmp_path)
    assert figure is not None and codes(diags) == ["W090"]
    body = figure.body
    limited = next(i for i, s in enumerate(body.segments) if s.limits[0] is not None)
    pipeline.angles[9, limited, 0] = body.segments[limited].limits[0][1] + 0.5  # type: ignore[index]
    figure, diags = compile_take(tmp_path)
    assert figure is None and "E096" in codes(diags)


@pytest.mark.parametrize(("rest", "take", "code"), [
    ("", "takes/bob.mtake", "E122"),
    (" via suit", "takes/bob.npz", "E123"),
    (" via siut", "takes/bob.mtake", "E030"),
    (" via suit offset 2s", "takes/bob.mtake", "E023"),
])
def test_errors_before_the_pipeline_do_not_run_it(tmp_path: Path, pipeline: FakePipeline, rest: str, take: str,
                                                  code: str) -> None:
    figure, diags = compile_take(tmp_path, rest, take)
    assert figure is None and codes(diags) == [code]
    assert not pipeline.calls


def test_a_tracker_for_another_class_is_a_type_error(tmp_path: Path, pipeline: FakePipeline) -> None:
    src = tmp_path / "scene.mar"
    src.write_text(ISSUE.format(fps=30, frames="", take="bob.mtake", rest=" via suit", cls="spider")
                   .replace("use std.human\n", "use std.human\nclass spider { segment leg parent root length 1m }\n"))
    diags = Diagnostics()
    assert compile_path(src, diags, recordings=RECORDINGS) is None and codes(diags) == ["E042"]
    assert diags.items[0].message == "tracker suit is for human; figure bob is a spider"


def test_npz_takes_accept_an_offset(tmp_path: Path) -> None:
    body = human(tmp_path)
    angles, root_at = motion(body, 61)
    (tmp_path / "takes").mkdir()
    save_take(tmp_path / "takes/bob.npz", Take("angles", 60.0, body.names, "human", angles, root_at))
    figure, diags = compile_take(tmp_path, " offset 3 from 2", "takes/bob.npz")
    assert figure is not None and not diags.items, diags.items
    got, _ = sample_figure(figure, np.array([2.0, 3.0, 29.0]))
    np.testing.assert_allclose(got, angles[[6, 8, 60]], atol=1e-12)  # 3 frames at 30 fps: 6 samples at 60 Hz
    figure, diags = compile_take(tmp_path, "", "takes/bob.npz")  # as before: no offset, from 0
    assert figure is not None and not diags.items
    np.testing.assert_allclose(sample_figure(figure, np.array([0.0, 30.0]))[0], angles[[0, 60]], atol=1e-12)


def test_a_missing_recording_through_the_real_pipeline(tmp_path: Path) -> None:
    """The one test that imports tracking.solving.pipeline itself: its PipelineError becomes E126."""
    import marionette_lang.tracking.solving.pipeline  # noqa: F401  (the real module, never skipped)
    figure, diags = compile_take(tmp_path)
    assert figure is None and codes(diags) == ["E126"], [diags.render(d) for d in diags.items]
    assert diags.items[0].message.startswith("take `takes/bob.mtake` via suit: ")


def test_a_simulated_walk_through_the_real_pipeline_plays_in_sync(tmp_path: Path) -> None:
    """End to end: a walk filmed by the simulator, recorded as `.mtake`, played `offset 12 from 5`:
    scene frame 5 + k shows the walk's frame 12 + k (the root, which the pipeline places best, is
    nearest there, and farther a frame either way)."""
    import marionette_lang.tracking.solving.pipeline  # noqa: F401  (the real module, never skipped)
    from marionette_lang.tracking.optics.calibrate import calibrate, grid_lights
    from marionette_lang.tracking.optics.camera import default_rig, dequantize, quantize, save_rig
    from marionette_lang.tracking.simulator.leds import garment
    from marionette_lang.tracking.simulator.simulate import simulate_frames
    from marionette_lang.tracking.wire.mtake import MtakeWriter

    (tmp_path / "walk.mar").write_text("use std.human\nscene w { fps 30; frames 0..60; "
                                       "figure ann : human { walk { steps 4 } } }\n")
    walk = compile_path(tmp_path / "walk.mar", Diagnostics(), recordings=RECORDINGS)
    assert walk is not None
    walker = walk.scene("w").figures[0]
    data, _ = simulate_frames(walk.scene("w"), "ann", 120.0, 0.3, True, 0.0, seed=1)
    with MtakeWriter(tmp_path / "walk.mtake", {"rate": 120.0}) as writer:
        writer.write_frames(data)
    truth, grid = default_rig(), grid_lights()
    uv = truth.project(grid)
    rig, _ = calibrate(grid, dequantize(quantize(uv + np.random.default_rng(11).normal(0.0, 0.3, uv.shape))),
                       names=[c.name for c in truth.cameras])
    (tmp_path / "calib").mkdir()
    save_rig(tmp_path / "calib/rig.json", rig)
    wear = garment(walker.body)
    leds = "\n".join(f"  led {' '.join(str(i) for i in np.flatnonzero(wear.group == g))} -> {walker.body.names[s]}"
                     for g, s in enumerate(wear.groups))
    text = ISSUE.format(fps=30, frames="", take="walk.mtake", rest=" via suit offset 12 from 5", cls="human")
    text = text.replace("  derive center_hip = mid(left_hip, right_hip)\n", "")  # the garment has a belt
    (tmp_path / "scene.mar").write_text(text.replace("  led 1 2 3 -> left_forearm\n", leds + "\n"))
    diags = Diagnostics()
    program = compile_path(tmp_path / "scene.mar", diags, recordings=RECORDINGS)
    assert program is not None and {d.code for d in diags.items} <= {"W122"}, [diags.render(d) for d in diags.items]
    scene = program.scene("take_two")
    assert scene.end == 5 + (241 - 1 - 48) // 4  # 2 s at 120 Hz, less the 0.4 s offset, at 30 fps
    frames = np.arange(5.0, scene.end + 1)
    _, root = sample_figure(scene.figures[0], frames)
    error = [float(np.median(np.linalg.norm(root - sample_figure(walker, frames - 5 + 12 + shift)[1], axis=1)))
             for shift in (-1, 0, 1)]
    assert error[1] < 0.005 and error[1] < min(error[0], error[2]) / 4, error
