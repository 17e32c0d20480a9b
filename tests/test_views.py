"""The axes renderer and tiled views (issue 17): `--style axes` draws each segment's coordinate
frame, `render --camera all` tiles every camera of the scene in one image (the thesis's viewports).

Real renders read back with OpenImageIO. Goldens: tests/golden/reach.axes.png and
tests/golden/stroll.all.png (`python -m tests.test_views` rewrites them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_render import read8

from marionette_lang.cli import main
from marionette_lang.compiler import load_program
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.preview.render import SHEET_GAP
from marionette_lang.runtime.axes import axes_local, axis_length
from marionette_lang.runtime.evaluate import joint_of_segment, pose_figure
from marionette_lang.runtime.skinning import pose_points

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("pyvista")

from marionette_lang.preview.view import AXIS_COLOURS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
REACH = ROOT / "tests" / "fixtures" / "render" / "reach.mar"
STROLL = ROOT / "tests" / "fixtures" / "render" / "stroll.mar"
GOLDEN = ROOT / "tests" / "golden"
SIZE = (160, 120)
GOLDEN_TOLERANCE = 2.0
LABEL = (slice(0, 24), slice(0, 72))  # the top-left corner where a tile's camera name is written


def read(path: Path) -> np.ndarray:
    return read8(path)[:, :, :3]


def render(source: Path, out: Path, *extra: str, size: tuple[int, int] = SIZE) -> np.ndarray:
    assert main(["render", str(source), "-o", str(out), "--size", f"{size[0]}x{size[1]}", *extra]) == 0
    return read(out)


def colour_count(pixels: np.ndarray, colour: tuple[int, int, int]) -> int:
    return int((np.abs(pixels.astype(np.int32) - np.array(colour)).max(axis=2) <= 10).sum())


# --- axes ------------------------------------------------------------------------------------

def test_axes_are_each_segments_frame() -> None:
    diags = Diagnostics()
    scene = load_program(REACH, diags)[1]  # type: ignore[index]
    figure = scene.figures[0]
    posed = pose_figure(figure, np.array([3.0]))
    world = (posed.placement @ posed.transforms)[0]
    ends, segments = axes_local(figure.body)
    joints = joint_of_segment(posed.skel)[segments]
    posed_ends = pose_points(ends.reshape(-1, 3), np.repeat(joints, 8), world).reshape(ends.shape)
    for s, seg in enumerate(figure.body.segments):
        w = world[joints[s]]
        np.testing.assert_allclose(posed_ends[s, :, 0], np.broadcast_to(w[:3, 3], (4, 3)), atol=1e-12)
        np.testing.assert_allclose(posed_ends[s, 0, 1], w[:3, 3] + seg.length * w[:3, 2], atol=1e-12)
        for a in range(3):
            np.testing.assert_allclose(posed_ends[s, 1 + a, 1], w[:3, 3] + axis_length(seg.radius) * w[:3, a],
                                       atol=1e-12)


def test_the_axes_style_draws_red_green_and_blue_lines(tmp_path: Path) -> None:
    pixels = render(REACH, tmp_path / "a.png", "--style", "axes", "--frames", "3", size=(320, 240))
    for colour in AXIS_COLOURS[1:]:
        assert colour_count(pixels, colour) > 40, colour
    assert colour_count(pixels, AXIS_COLOURS[0]) > 100  # the bones


def test_style_axes_blocks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "s.mar"
    src.write_text("use std.human\nscene s { style axes { }; figure a : female_50 { } }\n", encoding="utf-8")
    assert main(["check", str(src)]) == 0
    src.write_text("use std.human\nscene s { style axes { handless }; figure a : female_50 { } }\n", encoding="utf-8")
    assert main(["check", str(src)]) == 1
    assert "error[E072]: unknown option `handless` of style axes" in capsys.readouterr().err


# --- tiled views -----------------------------------------------------------------------------

def test_camera_all_tiles_each_camera_as_it_renders_alone(tmp_path: Path) -> None:
    tiled = render(REACH, tmp_path / "all.png", "--camera", "all", "--frames", "3")
    width, height = SIZE
    assert tiled.shape == (height, 2 * width + SHEET_GAP, 3)
    for k, camera in enumerate(("front", "above")):
        alone = render(REACH, tmp_path / f"{camera}.png", "--camera", camera, "--frames", "3")
        tile = tiled[:, k * (width + SHEET_GAP):k * (width + SHEET_GAP) + width]
        keep = np.ones((height, width), bool)
        keep[LABEL] = False  # the tile's label
        difference = np.abs(tile.astype(np.int32) - alone.astype(np.int32))[keep].mean()
        assert difference < 0.5, (camera, difference)
        assert np.abs(tile.astype(np.int32) - alone.astype(np.int32))[~keep].max() > 0  # the label is there


def test_camera_all_sequences_and_metadata(tmp_path: Path) -> None:
    assert main(["render", str(STROLL), "-o", str(tmp_path / "f.####.png"), "--camera", "all", "--frames", "0..1",
                 "--size", "80x60", "--style", "stick"]) == 0
    image = oiio.ImageInput.open(str(tmp_path / "f.0001.png"))
    spec = image.spec()
    image.close()
    assert (spec.width, spec.height) == (2 * 80 + SHEET_GAP, 2 * 60 + SHEET_GAP)
    assert "cameras wide, dolly, pan, orbit" in spec.getattribute("ImageDescription")


def test_camera_all_refuses_a_sheet(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["render", str(REACH), "-o", str(tmp_path / "s.png"), "--camera", "all", "--sheet", "2"]) == 1
    assert "error[E066]" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# --- goldens ---------------------------------------------------------------------------------

GOLDENS = {
    "reach.axes": (REACH, ("--style", "axes", "--frames", "3")),
    "stroll.all": (STROLL, ("--camera", "all", "--frames", "60", "--style", "stick")),
}


@pytest.mark.parametrize("name", sorted(GOLDENS))
def test_matches_golden(tmp_path: Path, name: str) -> None:
    source, extra = GOLDENS[name]
    got = render(source, tmp_path / "g.png", *extra).astype(np.float64)
    want = read(GOLDEN / f"{name}.png").astype(np.float64)
    assert got.shape == want.shape
    difference = np.abs(got - want).mean()
    assert difference < GOLDEN_TOLERANCE, f"{name}: mean difference {difference:.2f} levels"


def regenerate() -> None:
    for name, (source, extra) in GOLDENS.items():
        render(source, GOLDEN / f"{name}.png", *extra)
        print(f"rewrote tests/golden/{name}.png")


if __name__ == "__main__":
    regenerate()
