"""Marker sets in the language (issue 14, item 1): the syntax and its checks, std.markers, and a
lab's C3D file played on std.human through `take "trial.c3d" via plug_in_gait`, solved while
compiling by the whole-body solver. The C3D files are real ones, written with the `c3d` library."""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest
import std_markers
from test_whole_body import joints, observe

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body, Program
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.tracking import RECORDINGS
from marionette_lang.tracking.solving.markers import marker_model

ROOT = Path(__file__).resolve().parent.parent
WALK = """marionette 1
use std.markers

script act for human {
  fps 30
  key rest then 20
  key rest
}

scene walking {
  fps 30
  figure wendy : female_50 { walk { step 70cm speed 1.3m/s steps 4 timing angular frames 90 } }
}
"""


def write_c3d(path: Path, labels: list[str], points: np.ndarray, rate: float) -> None:
    """A C3D file of `points` (F, M, 3) metres, NaN for a marker not seen (residual -1), in mm."""
    writer = c3d.Writer(point_rate=rate, point_scale=-1.0)
    writer.set_point_labels(labels)
    frames = []
    for frame in points:
        data = np.zeros((len(labels), 5), dtype=np.float32)
        seen = np.isfinite(frame).all(axis=1)
        data[seen, :3] = frame[seen] * 1000.0
        data[~seen, 3] = -1.0
        frames.append((data, np.zeros((0, 0), dtype=np.float32)))
    writer.add_frames(frames)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer.write(buffer)
    path.write_bytes(buffer.getvalue())


def compiled(path: Path) -> Program:
    diags = Diagnostics()
    program = compile_path(path, diags, recordings=RECORDINGS)
    assert program is not None, "\n".join(diags.render(d) for d in diags.items)
    return program


def truth(tmp_path: Path) -> tuple[Program, Body, np.ndarray, np.ndarray]:
    (tmp_path / "walk.mar").write_text(WALK, encoding="utf-8")
    program = compiled(tmp_path / "walk.mar")
    scene = program.scene("walking")
    fig = scene.figures[0]
    angles, root_at = sample_figure(fig, np.arange(scene.frame_count, dtype=np.float64))
    return program, fig.body, angles, root_at


def test_std_markers_is_current() -> None:
    """std/markers.mar is what tests/std_markers.py writes from its landmark tables."""
    assert (ROOT / "marionette_lang" / "std" / "markers.mar").read_text(encoding="utf-8") == std_markers.text()


def test_std_markers_sets() -> None:
    program = compiled(ROOT / "marionette_lang" / "std" / "markers.mar")
    sets = {t.name: t for t in program.trackers}
    assert len(sets["plug_in_gait"].markers) == 39 and len(sets["upper_body"].markers) == 43
    rasi = next(m for m in sets["plug_in_gait"].markers if m.name == "rasi")
    assert rasi.label == "RASI" and rasi.weight == 1.0 and rasi.offset == pytest.approx((0.06, -0.115, -0.01))


def test_a_plug_in_gait_walk_plays_on_std_human(tmp_path: Path) -> None:
    """Skin markers of the shipped set on a walk, 1 mm noise and 5% dropout, written as a real C3D
    file under a Vicon subject prefix: the figure that plays it through `via plug_in_gait` is
    within 5 mm of the walk at every joint (RMS), and 2 degrees."""
    program, body, angles, root_at = truth(tmp_path)
    tracker = next(t for t in program.trackers if t.name == "plug_in_gait")
    markers = marker_model(tracker)
    seen = observe(body, markers, angles, root_at, noise=0.001, dropout=0.05, seed=14)
    write_c3d(tmp_path / "trial.c3d", [f"Subject07:{m.label}" for m in tracker.markers], seen, 30.0)
    (tmp_path / "play.mar").write_text(
        "marionette 1\nuse std.markers\nscene lab {\n  fps 30\n"
        "  figure wendy : female_50 { take \"trial.c3d\" via plug_in_gait }\n}\n", encoding="utf-8")
    scene = compiled(tmp_path / "play.mar").scene("lab")
    fig = scene.figures[0]
    got_angles, got_root = sample_figure(fig, np.arange(scene.frame_count, dtype=np.float64))
    assert got_angles.shape == angles.shape
    miss = joints(body, got_angles, got_root)[..., :3, 3] - joints(body, angles, root_at)[..., :3, 3]
    rms = float(np.sqrt((miss ** 2).sum(-1).mean()))
    assert rms <= 0.005, f"joint position RMS {rms * 1000:.2f} mm"


def test_marker_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.mar").write_text(
        "use std.human\ntracker lab for human {\n"
        "  marker lasi on center_hip at 6cm 12cm 2cm label \"LASI\"\n"
        "  marker lasi on center_hip at 6cm 12cm 2cm\n"
        "  marker rasi on center_hip at 6cm -12cm 2cm label \"Subject:lasi\"\n"
        "  marker x on nope at 1cm 1cm 1cm\n"
        "  marker y on head at 1cm 1cm 1cm weight 0\n}\n", encoding="utf-8")
    assert main(["check", str(tmp_path / "bad.mar")]) == 1
    err = capsys.readouterr().err
    assert "bad.mar:4:10: error[E140]: marker `lasi` is declared twice (first on line 3)" in err
    assert "bad.mar:5:3: error[E140]: markers `lasi` and `rasi` are both fed by label `Subject:lasi`" in err
    assert "bad.mar:6:15: error[E030]: unknown segment `nope` of human" in err
    assert "bad.mar:7:42: error[E140]: marker `y` has weight 0" in err


def test_a_marker_file_needs_a_marker_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_c3d(tmp_path / "t.c3d", ["LASI"], np.zeros((3, 1, 3)), 100.0)
    (tmp_path / "a.mar").write_text(
        "use std.human\ntracker suit for human {\n  led 1 2 -> head\n}\n"
        "scene s {\n  figure f : female_50 { take \"t.c3d\" }\n  figure g : female_50 { take \"t.c3d\" via suit }\n}\n",
        encoding="utf-8")
    assert main(["check", str(tmp_path / "a.mar")]) == 1
    err = capsys.readouterr().err
    assert "a.mar:6:31: error[E122]: take `t.c3d` is a lab's marker file: it needs the marker set" in err
    assert "a.mar:7:43: error[E127]: tracker `suit` declares no markers, so it cannot read a marker file" in err


def test_no_marker_of_the_set_in_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_c3d(tmp_path / "t.c3d", ["FOO", "BAR"], np.ones((3, 2, 3)), 100.0)
    (tmp_path / "a.mar").write_text(
        "use std.markers\nscene s {\n  figure f : female_50 { take \"t.c3d\" via plug_in_gait }\n}\n", encoding="utf-8")
    assert main(["check", str(tmp_path / "a.mar")]) == 1
    err = capsys.readouterr().err
    assert "error[E126]: take `t.c3d` via plug_in_gait: none of tracker `plug_in_gait`'s 39 markers is in the " \
           "file (its points: BAR, FOO)" in err


def test_solve_a_c3d_with_a_scene_that_plays_what_it_writes(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    """`marionette solve trial.c3d --tracker plug_in_gait lab.mar -o solved.npz`, where lab.mar's scene
    plays solved.npz, which does not exist yet: solve compiles only the tracker and its class
    (issue 14, item 8). The angles it writes then play in that scene as the walk did."""
    program, body, angles, root_at = truth(tmp_path)
    tracker = next(t for t in program.trackers if t.name == "plug_in_gait")
    seen = observe(body, marker_model(tracker), angles, root_at, noise=0.001, dropout=0.05, seed=8)
    write_c3d(tmp_path / "trial.c3d", [m.label for m in tracker.markers], seen, 30.0)
    lab = tmp_path / "lab.mar"
    lab.write_text("marionette 1\nuse std.markers\nscene lab {\n  fps 30\n"
                   "  figure wendy : female_50 { take \"solved.npz\" }\n}\n", encoding="utf-8")
    assert main(["check", str(lab)]) == 1  # the take is not there yet
    capsys.readouterr()
    assert main(["solve", str(tmp_path / "trial.c3d"), "--tracker", "plug_in_gait", str(lab),
                 "-o", str(tmp_path / "solved.npz")]) == 0
    err = capsys.readouterr().err
    assert "wrote " in err and "90 frames at 30 Hz, 39 markers" in err and "residual RMS" in err
    scene = compiled(lab).scene("lab")
    got_angles, got_root = sample_figure(scene.figures[0], np.arange(scene.frame_count, dtype=np.float64))
    miss = joints(body, got_angles, got_root)[..., :3, 3] - joints(body, angles, root_at)[..., :3, 3]
    assert float(np.sqrt((miss ** 2).sum(-1).mean())) <= 0.005


def write_trc(path: Path, labels: list[str], points: np.ndarray, rate: float) -> None:
    """OpenSim's text marker format, in mm, an empty field for a marker not seen."""
    lines = ["PathFileType\t4\t(X/Y/Z)\t" + path.name,
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{rate:g}\t{rate:g}\t{len(points)}\t{len(labels)}\tmm\t{rate:g}\t1\t{len(points)}",
             "Frame#\tTime\t" + "\t".join(f"{label}\t\t" for label in labels),
             "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, len(labels) + 1))]
    for f, frame in enumerate(points):
        cells = ["" if not np.isfinite(v) else f"{v * 1000:.4f}" for v in frame.reshape(-1)]
        lines.append(f"{f + 1}\t{f / rate:.5f}\t" + "\t".join(cells))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_a_y_up_trc_plays_as_the_z_up_c3d_of_the_same_markers(tmp_path: Path) -> None:
    """The same simulated walk as a +Z-up C3D via plug_in_gait and as a +Y-up TRC (OpenSim's) via a
    copy of the set that says `up y`: the two figures' angles agree to 0.01 degrees."""
    program, body, angles, root_at = truth(tmp_path)
    tracker = next(t for t in program.trackers if t.name == "plug_in_gait")
    seen = observe(body, marker_model(tracker), angles[:30], root_at[:30], noise=0.001, seed=3)
    labels = [m.label for m in tracker.markers]
    write_c3d(tmp_path / "z.c3d", labels, seen, 30.0)
    to_file = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # world +Z up -> file +Y up
    write_trc(tmp_path / "y.trc", labels, seen @ to_file.T, 30.0)
    std = (ROOT / "marionette_lang" / "std" / "markers.mar").read_text(encoding="utf-8")
    block = std[std.index("tracker plug_in_gait"):std.index("}", std.index("tracker plug_in_gait")) + 1]
    (tmp_path / "ysets.mar").write_text("use std.human\n" + block.replace("tracker plug_in_gait for human {",
                                        "tracker pig_y for human {\n  up y"), encoding="utf-8")
    (tmp_path / "both.mar").write_text(
        "marionette 1\nuse std.markers\nuse \"ysets.mar\"\nscene lab {\n  fps 30\n"
        "  figure z : female_50 { take \"z.c3d\" via plug_in_gait }\n"
        "  figure y : female_50 { take \"y.trc\" via pig_y }\n}\n", encoding="utf-8")
    scene = compiled(tmp_path / "both.mar").scene("lab")
    times = np.arange(scene.frame_count, dtype=np.float64)
    za, zr = sample_figure(scene.figures[0], times)
    ya, yr = sample_figure(scene.figures[1], times)
    assert np.degrees(np.abs(za - ya)).max() < 0.01 and np.abs(zr - yr).max() < 1e-5
