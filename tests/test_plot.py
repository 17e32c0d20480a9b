"""`marionette plot` and `diff --motion --plot` (issue 17): the curves drawn are the runtime's.

Everything is real: the command writes the PNG or SVG and its CSV, the curves are read back from
the CSV and from the matplotlib Line2D data, and compared with the runtime's own sampling.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main
from marionette_lang.compiler import load_program
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Clip, Scene
from marionette_lang.graphs.curves import AXES, angle_curves
from marionette_lang.graphs.draw import curve_gid, curves_figure
from marionette_lang.runtime.evaluate import pose_figure
from marionette_lang.runtime.inbetween import sample_figure

oiio = pytest.importorskip("OpenImageIO")

ROOT = Path(__file__).resolve().parent.parent
WAVE = ROOT / "examples" / "wave.mar"
WALK = ROOT / "examples" / "walk.mar"


def scene_of(path: Path) -> Scene:
    diags = Diagnostics()
    loaded = load_program(path, diags)
    assert loaded is not None
    return loaded[1]


def runtime_degrees(scene: Scene, figure_name: str) -> tuple[np.ndarray, list[str]]:
    figure = next(f for f in scene.figures if f.name == figure_name)
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    angles, _ = sample_figure(figure, frames)
    return np.degrees(angles), [s.name for s in figure.body.segments]


def read_table(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array([[float(v) if v else math.nan for v in row] for row in rows[1:]])


def test_plot_writes_the_curves_the_runtime_plays(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "curves.png"
    assert main(["plot", str(WAVE), "--figure", "alice", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().err
    image = oiio.ImageInput.open(str(out))
    assert image is not None and image.spec().width >= 800
    image.close()
    header, table = read_table(tmp_path / "curves.csv")
    scene = scene_of(WAVE)
    degrees, names = runtime_degrees(scene, "alice")
    assert header[0] == "frame"
    np.testing.assert_array_equal(table[:, 0], np.arange(scene.start, scene.end + 1))
    assert len(header) > 3
    for column, name in enumerate(header[1:], start=1):
        segment, axis = name.split(".")
        np.testing.assert_array_equal(table[:, column], degrees[:, names.index(segment), AXES.index(axis)])
    # the default: the segments that move, and only those
    moving = {n for n, m in zip(names, np.ptp(degrees, axis=0).max(axis=1) > 0, strict=True) if m}
    assert {h.split(".")[0] for h in header[1:]} == moving


def test_the_line_data_are_the_runtime_angles_with_keys_limits_and_spans() -> None:
    scene = scene_of(WAVE)
    figure = scene.figures[0]
    curves = angle_curves(scene, figure, ("left_arm", "left_forearm", "left_hand"))
    fig = curves_figure(curves)
    degrees, names = runtime_degrees(scene, figure.name)
    lines = {line.get_gid(): line for ax in fig.axes for line in ax.get_lines() if line.get_gid()}
    clip = figure.clips[0]
    assert isinstance(clip, Clip)
    keys = [clip.start + k / clip.rate for k in clip.key_frames]
    for segment in curves.segments:
        for a, axis in enumerate(AXES):
            line = lines[curve_gid(segment, axis)]
            np.testing.assert_array_equal(line.get_xdata(), np.arange(scene.start, scene.end + 1))
            np.testing.assert_array_equal(line.get_ydata(), degrees[:, names.index(segment), a])
            marks = lines[f"keys:{curve_gid(segment, axis)}"]
            np.testing.assert_array_equal(marks.get_xdata(), [k for k in keys if scene.start <= k <= scene.end])
    # limits shaded: a band per limited axis spanning exactly lo..hi degrees
    left_arm = next(s for s in figure.body.segments if s.name == "left_arm")
    lo, hi = (math.degrees(v) for v in left_arm.limits[0])
    bands = [(p.get_y(), p.get_y() + p.get_height()) for p in fig.axes[0].patches]  # axhspan's Rectangles
    assert any(abs(y0 - lo) < 1e-9 and abs(y1 - hi) < 1e-9 for y0, y1 in bands), (lo, hi, bands)
    labels = [t.get_text() for t in fig.axes[0].texts]
    assert labels == [f"script wave  {scene.start}..{scene.end}"]


def test_each_source_span_is_labelled(tmp_path: Path) -> None:
    scene = scene_of(WALK)
    sam = next(f for f in scene.figures if f.name == "sam")
    curves = angle_curves(scene, sam, ("left_thigh",))
    assert [(s.label, s.first, s.last) for s in curves.spans] == [("walk", scene.start, scene.end)]
    out = tmp_path / "walk.svg"
    assert main(["plot", str(WALK), "--figure", "sam", "--segments", "left_thigh,left_leg", "-o", str(out)]) == 0
    svg = out.read_text(encoding="utf-8")
    assert 'id="left_thigh.x"' in svg and 'id="left_leg.z"' in svg and "walk" in svg
    header, table = read_table(tmp_path / "walk.csv")
    degrees, names = runtime_degrees(scene, "sam")
    assert header[1:4] == ["left_thigh.x", "left_thigh.y", "left_thigh.z"]
    np.testing.assert_array_equal(table[:, 1:4], degrees[:, names.index("left_thigh")])


@pytest.mark.parametrize(("extra", "code", "words"), [
    (("--figure", "alise"), "E076", "did you mean `alice`"),
    (("--segments", "left_arn"), "E076", "did you mean `left_arm`"),
    (("-o", "OUT/curves.pdf"), "E077", "a plot is .png or .svg"),
    (("-o", "OUT/missing/curves.png"), "E061", "does not exist"),
])
def test_bad_arguments_exit_1_and_write_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                extra: tuple[str, ...], code: str, words: str) -> None:
    extra = tuple(e.replace("OUT", str(tmp_path)) for e in extra)
    out = ("-o", str(tmp_path / "curves.png")) if "-o" not in extra else ()
    assert main(["plot", str(WAVE), *out, *extra]) == 1
    err = capsys.readouterr().err
    assert f"error[{code}]" in err and words in err, err
    assert list(tmp_path.iterdir()) == []


def test_several_figures_need_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(WALK), "-o", str(tmp_path / "c.png")]) == 1
    assert "say which with --figure" in capsys.readouterr().err


# --- diff --motion --plot ------------------------------------------------------------------------

def test_diff_plot_draws_each_joints_deviation_per_frame(tmp_path: Path) -> None:
    old = tmp_path / "old.mar"
    new = tmp_path / "new.mar"
    text = WAVE.read_text(encoding="utf-8")
    old.write_text(text, encoding="utf-8")
    changed = text.replace("key arm_up      then 8", "key arm_up      then 14")
    assert changed != text
    new.write_text(changed, encoding="utf-8")
    out = tmp_path / "dev.png"
    assert main(["diff", "--motion", "--plot", str(out), str(old), str(new)]) == 1  # they differ
    assert out.stat().st_size > 0
    header, table = read_table(tmp_path / "dev.csv")
    a, b = scene_of(old), scene_of(new)
    frames = np.arange(max(a.start, b.start), min(a.end, b.end) + 1, dtype=np.float64)
    np.testing.assert_array_equal(table[:, 0], frames)
    pa, pb = pose_figure(a.figures[0], frames), pose_figure(b.figures[0], frames)
    wa = (pa.placement @ pa.transforms)[..., :3, 3]
    wb = (pb.placement @ pb.transforms)[..., :3, 3]
    assert header[1].startswith("wave/alice/root/")
    for column, name in enumerate(header[1:], start=1):
        j = pa.skel.paths.index(name.split("/", 2)[2])
        np.testing.assert_allclose(table[:, column], np.linalg.norm(wa[:, j] - wb[:, j], axis=1), atol=1e-12)
    assert table[:, 1:].max() > 0.1


def test_diff_plot_needs_motion(tmp_path: Path) -> None:
    assert main(["diff", "--plot", str(tmp_path / "d.png"), str(WAVE), str(WAVE)]) == 2
    assert list(tmp_path.iterdir()) == []
