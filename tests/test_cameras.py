"""Cameras that frame their subject (issue 17): `around`, `look at FIGURE`, `follow`, `frame all`.

The scene is tests/fixtures/render/stroll.mar: a figure placed at (3, -2) walking a little over
5 m at 30 degrees. The camera paths are checked against the runtime's root positions, the USD
camera is read back with pxr, and the acceptance is measured on rendered contact sheets read back
with OpenImageIO: the figure's pixels lie inside every tile and fill at least a quarter of its
height. Goldens: tests/golden/stroll.CAMERA.png (`python -m tests.test_cameras` rewrites them).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_render import read8

from marionette_lang.cli import main
from marionette_lang.compiler import load_program
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Scene
from marionette_lang.preview.render import SHEET_GAP
from marionette_lang.runtime.camera import camera_path, figures_motion, fit_view, look_at_matrices, view_basis
from marionette_lang.runtime.evaluate import pose_figure

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("pyvista")

ROOT = Path(__file__).resolve().parent.parent
STROLL = ROOT / "tests" / "fixtures" / "render" / "stroll.mar"
GOLDEN = ROOT / "tests" / "golden"
TILE = (160, 120)
TILES = 6
GOLDEN_TOLERANCE = 2.0  # mean absolute difference, in 8-bit levels


def stroll() -> Scene:
    diags = Diagnostics()
    loaded = load_program(STROLL, diags)
    assert loaded is not None, [diags.render(d) for d in diags.items]
    return loaded[1]


def worlds(scene: Scene) -> list[np.ndarray]:
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    out = []
    for figure in scene.figures:
        posed = pose_figure(figure, frames)
        out.append(posed.placement @ posed.transforms)
    return out


read = read8


def tiles(sheet: np.ndarray, count: int, size: tuple[int, int]) -> list[np.ndarray]:
    width, height = size
    columns = math.ceil(math.sqrt(count))
    out = []
    for k in range(count):
        row, col = divmod(k, columns)
        y, x = row * (height + SHEET_GAP), col * (width + SHEET_GAP)
        out.append(sheet[y:y + height, x:x + width])
    return out


def stick_mask(pixels: np.ndarray) -> np.ndarray:
    """The stick figure's yellow: not the grey background, grid or frame label."""
    rgb = pixels[:, :, :3].astype(np.int32)
    return (rgb[:, :, 0] - rgb[:, :, 2] > 60) & (rgb[:, :, 1] - rgb[:, :, 2] > 40)


def render_sheet(out: Path, camera: str, size: tuple[int, int] = TILE, count: int = TILES) -> np.ndarray:
    assert main(["render", str(STROLL), "-o", str(out), "--camera", camera, "--sheet", str(count),
                 "--size", f"{size[0]}x{size[1]}", "--style", "stick"]) == 0
    return read(out)


# --- the camera paths --------------------------------------------------------------------------

def test_the_walk_goes_over_five_metres_away_from_the_origin() -> None:
    scene = stroll()
    root = worlds(scene)[0][:, 0, :3, 3]
    assert np.linalg.norm(root[-1, :2] - root[0, :2]) > 5.0
    assert np.linalg.norm(root[0, :2]) > 3.0


def test_around_and_look_at_aim_at_the_root_at_every_frame() -> None:
    scene = stroll()
    roots, box = figures_motion(scene.figures, worlds(scene))
    count = scene.frame_count
    for name in ("orbit", "pan", "dolly"):
        camera = next(c for c in scene.cameras if c.name == name)
        path = camera_path(camera, count, roots, box, 4 / 3)
        np.testing.assert_allclose(path.targets, roots["ann"], atol=1e-12)
    orbit = next(c for c in scene.cameras if c.name == "orbit")
    path = camera_path(orbit, count, roots, box, 4 / 3)
    np.testing.assert_allclose(path.eyes, np.broadcast_to(roots["ann"][0] + np.array(orbit.eye), (count, 3)))
    assert np.linalg.norm(path.eyes[0] - roots["ann"][0]) == pytest.approx(5.0)


def test_follow_keeps_the_offset_to_the_figure() -> None:
    scene = stroll()
    roots, box = figures_motion(scene.figures, worlds(scene))
    dolly = next(c for c in scene.cameras if c.name == "dolly")
    path = camera_path(dolly, scene.frame_count, roots, box, 4 / 3)
    offsets = path.eyes - roots["ann"]
    np.testing.assert_allclose(offsets, np.broadcast_to(dolly.eye, offsets.shape), atol=1e-9)


def test_frame_all_keeps_its_direction_and_sees_every_corner() -> None:
    scene = stroll()
    roots, (lo, hi) = figures_motion(scene.figures, worlds(scene))
    wide = next(c for c in scene.cameras if c.name == "wide")
    path = camera_path(wide, scene.frame_count, roots, (lo, hi), 4 / 3)
    assert np.ptp(path.eyes, axis=0).max() == 0.0  # a fitted view stands still
    direction = np.array(wide.target) - np.array(wide.eye)
    seen = path.targets[0] - path.eyes[0]
    np.testing.assert_allclose(seen / np.linalg.norm(seen), direction / np.linalg.norm(direction), atol=1e-12)
    forward, right, up = view_basis(seen)
    half = math.radians(45.0) / 2
    for corner in np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T:
        rel = corner - path.eyes[0]
        depth = rel @ forward
        assert abs(rel @ up) <= depth * math.tan(half) + 1e-9
        assert abs(rel @ right) <= depth * math.tan(half) * 4 / 3 + 1e-9


def test_fit_view_is_tight() -> None:
    """The box touches the view at 1x margin: one corner lies on the frustum's edge."""
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([4.0, 1.0, 2.0])
    eye, _ = fit_view(np.array([0.0, 1.0, 0.0]), lo, hi, math.radians(40), 1.5, margin=1.0)
    rel = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T - eye
    ratio = np.maximum(np.abs(rel[:, 0]) / (rel[:, 1] * math.tan(math.radians(20)) * 1.5),
                       np.abs(rel[:, 2]) / (rel[:, 1] * math.tan(math.radians(20))))
    assert ratio.max() == pytest.approx(1.0)


def test_look_at_matrices_look_down_minus_z() -> None:
    eyes = np.array([[0.0, -5.0, 1.0], [1.0, 1.0, 1.0]])
    targets = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])  # the second looks at its own eye
    m = look_at_matrices(eyes, targets)
    np.testing.assert_allclose(-m[0, :3, 2], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(m[0, :3, 1], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(m[1, :3, 2], m[0, :3, 2])  # keeps the frame before's direction


# --- USD -------------------------------------------------------------------------------------

def test_moving_cameras_are_written_with_an_animated_transform(tmp_path: Path) -> None:
    from pxr import Gf, Usd, UsdGeom

    out = tmp_path / "stroll.usda"
    assert main(["compile", str(STROLL), "-o", str(out)]) == 0
    stage = Usd.Stage.Open(str(out))
    scene = stroll()
    roots, _ = figures_motion(scene.figures, worlds(scene))
    for name in ("dolly", "pan", "orbit"):
        camera = UsdGeom.Camera(stage.GetPrimAtPath(f"/stroll/{name}"))
        op = camera.GetPrim().GetAttribute("xformOp:transform")
        assert op.GetTimeSamples() == [float(f) for f in range(scene.start, scene.end + 1)]
        for frame in (0, 60, 119):
            gf = camera.GetCamera(Usd.TimeCode(frame))
            frustum = gf.frustum
            position = np.array(frustum.position)
            aim = position + np.array(frustum.ComputeViewDirection())
            root = roots["ann"][frame]
            # the view passes through the root: the root lies on the line from the eye along the view
            to_root = root - position
            along = to_root @ (aim - position)
            np.testing.assert_allclose(position + along * (aim - position), root, atol=1e-6)
        del gf
    wide = stage.GetPrimAtPath("/stroll/wide").GetAttribute("xformOp:transform")
    assert wide.GetTimeSamples() == []  # a fitted view is fixed: no samples
    assert isinstance(wide.Get(), Gf.Matrix4d)


# --- the acceptance, from the pixels -------------------------------------------------------------

@pytest.mark.parametrize("camera", ["wide", "dolly"])
def test_the_walker_stays_in_every_frame_and_fills_a_quarter_of_it(tmp_path: Path, camera: str) -> None:
    size = (320, 240)
    sheet = render_sheet(tmp_path / f"{camera}.png", camera, size, 8)
    width, height = size
    for k, tile in enumerate(tiles(sheet, 8, size)):
        mask = stick_mask(tile)
        assert mask.sum() > 100, f"tile {k}: no figure"
        ys, xs = np.nonzero(mask)
        assert xs.min() > 1 and xs.max() < width - 2 and ys.min() > 1 and ys.max() < height - 2, \
            (camera, k, xs.min(), xs.max(), ys.min(), ys.max())
        fill = (ys.max() - ys.min() + 1) / height
        assert fill >= 0.25, (camera, k, fill)


def test_the_ground_grid_covers_the_walk() -> None:
    """The grid reaches a metre beyond the motion's box on every side."""
    from marionette_lang.preview.view import GRID_MARGIN, grid_bounds

    scene = stroll()
    _, (lo, hi) = figures_motion(scene.figures, worlds(scene))
    low, high = grid_bounds(lo, hi)
    assert low[0] <= lo[0] - GRID_MARGIN + 1e-9 and high[0] >= hi[0] + GRID_MARGIN - 1e-9
    assert low[1] <= lo[1] - GRID_MARGIN + 1e-9 and high[1] >= hi[1] + GRID_MARGIN - 1e-9
    assert high[0] > 7.0  # the old grid stopped at 3 m


# --- goldens ---------------------------------------------------------------------------------

CAMERAS = ("wide", "dolly", "pan", "orbit")


def golden_path(camera: str) -> Path:
    return GOLDEN / f"stroll.{camera}.png"


@pytest.mark.parametrize("camera", CAMERAS)
def test_matches_golden(tmp_path: Path, camera: str) -> None:
    got = render_sheet(tmp_path / "sheet.png", camera, TILE, 4).astype(np.float64)
    want = read(golden_path(camera)).astype(np.float64)
    assert got.shape == want.shape
    difference = np.abs(got - want).mean()
    assert difference < GOLDEN_TOLERANCE, f"{camera}: mean difference {difference:.2f} levels"


def regenerate() -> None:
    """Rewrite the goldens from the current renderer (`python -m tests.test_cameras`)."""
    for camera in CAMERAS:
        render_sheet(golden_path(camera), camera, TILE, 4)
        print(f"rewrote {golden_path(camera).relative_to(ROOT)}")


if __name__ == "__main__":
    regenerate()
