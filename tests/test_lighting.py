"""The lit cloud (issue 17): Lambert shading on the cloud's normals, in render and in preview.

tests/fixtures/render/lit.mar's figure faces a camera for which world +Y is the picture's right.
Lit from +Y, her right half (in the picture) is brighter on average than her left; lit from -Y
the other way round; with `light { off }` the halves match. Measured on pixels read back with
OpenImageIO (render) and from the preview window's own screenshot. Goldens:
tests/golden/lit.SCENE.png (`python -m tests.test_lighting` rewrites them).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
import pytest
from test_render import read8

from marionette_lang.cli import build_parser, main
from marionette_lang.commands.options import load_scene
from marionette_lang.core.ir import Light
from marionette_lang.preview.colour import LUT_SIZE, linear_to_srgb, srgb_lut, to_bytes
from marionette_lang.runtime.shading import lambert, light_in_joints

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("pyvista")

from marionette_lang.preview.view import BACKGROUND, GRID_COLOUR, cloud_point_size  # noqa: E402
from marionette_lang.preview.window import open_preview  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
LIT = ROOT / "tests" / "fixtures" / "render" / "lit.mar"
GOLDEN = ROOT / "tests" / "golden"
SIZE = (320, 240)
MARGIN = 1.08  # the lit half's mean brightness over the other's, at least (measured 1.12-1.18)
GOLDEN_TOLERANCE = 2.0


def read(path: Path) -> np.ndarray:
    return read8(path)[:, :, :3]


def figure_mask(rgb: np.ndarray) -> np.ndarray:
    pixels = rgb.astype(np.int32)

    def far_from(colour: tuple[float, float, float]) -> np.ndarray:
        return np.abs(pixels - np.round(np.array(colour) * 255).astype(np.int32)).max(axis=2) > 12

    return far_from(BACKGROUND) & far_from(GRID_COLOUR)


def halves(rgb: np.ndarray) -> tuple[float, float]:
    """Mean brightness (Rec. 709 luma of the sRGB bytes) of the figure's left and right halves,
    split at the middle of its box in the picture."""
    mask = figure_mask(rgb)
    height, width = mask.shape
    inside = np.zeros_like(mask)  # the figure's part of the picture: not the preview's text or timeline
    inside[int(0.12 * height):int(0.85 * height), int(0.25 * width):int(0.75 * width)] = True
    ys, xs = np.nonzero(mask & inside)
    assert len(xs) > 500, "hardly any figure"
    middle = (xs.min() + xs.max()) / 2
    luma = rgb.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])
    left = luma[ys[xs < middle], xs[xs < middle]].mean()
    right = luma[ys[xs > middle], xs[xs > middle]].mean()
    return float(left), float(right)


def render_scene(tmp_path: Path, scene: str) -> np.ndarray:
    out = tmp_path / f"{scene}.png"
    assert main(["render", str(LIT), "--scene", scene, "-o", str(out), "--size", f"{SIZE[0]}x{SIZE[1]}",
                 "--style", "cloud"]) == 0
    return read(out)


def test_lambert_is_ambient_plus_the_cosine() -> None:
    light = Light(direction=(0.0, -1.0, 0.0), ambient=0.25)
    normals = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.6, 0.8]], dtype=np.float32)
    world = np.eye(4)[None]  # one joint, at the origin, unturned
    got = lambert(normals, [(0, 4, 0)], light_in_joints(world, light), light)
    np.testing.assert_allclose(got, [1.0, 0.25, 0.25, 0.25 + 0.75 * 0.6], rtol=1e-6)
    # a joint turned 90 degrees about z: its +x normal now faces world +y, the light's source
    turned = np.eye(4)
    turned[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    got = lambert(normals[2:3], [(0, 1, 0)], light_in_joints(turned[None], light), light)
    np.testing.assert_allclose(got, [1.0], rtol=1e-6)


def test_the_encoding_table_matches_the_transfer_function() -> None:
    values = np.linspace(0.0, 1.0, 10_001)
    exact = to_bytes(linear_to_srgb(values))
    looked_up = srgb_lut()[(values * (LUT_SIZE - 1) + 0.5).astype(int)]  # as the view does
    assert np.abs(looked_up.astype(int) - exact.astype(int)).max() <= 1


def test_point_sizes_follow_the_picture_and_the_density() -> None:
    assert cloud_point_size(480, 20_000) == 3.0
    assert cloud_point_size(1080, 20_000) == 6.0
    assert cloud_point_size(480, 100_000) == 2.0  # bench row 3c's cloud keeps its size
    assert cloud_point_size(120, 4000) == 2.0


@pytest.mark.parametrize(("scene", "brighter"), [("side", "right"), ("other", "left")])
def test_the_lit_side_is_brighter_in_render(tmp_path: Path, scene: str, brighter: str) -> None:
    left, right = halves(render_scene(tmp_path, scene))
    lit, dark = (right, left) if brighter == "right" else (left, right)
    assert lit > MARGIN * dark, (scene, left, right)


def test_unlit_halves_match(tmp_path: Path) -> None:
    left, right = halves(render_scene(tmp_path, "flat"))
    assert abs(left - right) < 0.03 * max(left, right), (left, right)  # measured 0.7%


def preview_pixels(scene: str) -> np.ndarray:
    args = build_parser().parse_args(["preview", str(LIT), "--scene", scene])
    window, diags = open_preview(args.file, partial(load_scene, args), watch=False, off_screen=True, echo=False,
                                 window_size=SIZE)
    assert window is not None, [diags.render(d) for d in diags.items]
    try:
        window.set_frame(0)
        return np.asarray(window.screenshot())[:, :, :3]
    finally:
        window.close()


@pytest.mark.parametrize(("scene", "brighter"), [("side", "right"), ("other", "left")])
def test_the_lit_side_is_brighter_in_preview(scene: str, brighter: str) -> None:
    left, right = halves(preview_pixels(scene))
    lit, dark = (right, left) if brighter == "right" else (left, right)
    assert lit > MARGIN * dark, (scene, left, right)


SCENES = ("side", "flat", "warm")


def golden_path(scene: str) -> Path:
    return GOLDEN / f"lit.{scene}.png"


@pytest.mark.parametrize("scene", SCENES)
def test_matches_golden(tmp_path: Path, scene: str) -> None:
    got = render_scene(tmp_path, scene).astype(np.float64)
    want = read(golden_path(scene)).astype(np.float64)
    assert got.shape == want.shape
    difference = np.abs(got - want).mean()
    assert difference < GOLDEN_TOLERANCE, f"{scene}: mean difference {difference:.2f} levels"


def regenerate() -> None:
    for scene in SCENES:
        assert main(["render", str(LIT), "--scene", scene, "-o", str(golden_path(scene)),
                     "--size", f"{SIZE[0]}x{SIZE[1]}", "--style", "cloud"]) == 0
        print(f"rewrote {golden_path(scene).relative_to(ROOT)}")


if __name__ == "__main__":
    regenerate()


def test_the_shading_follows_the_pose() -> None:
    """Each frame relights the posed cloud: the colours the mesh holds are the runtime's Lambert
    of that frame's normals, and they change where the figure moves."""
    from marionette_lang.compiler import load_program
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.preview.colour import linear_to_srgb
    from marionette_lang.preview.view import SceneView, offscreen_plotter
    from marionette_lang.runtime.evaluate import figure_cloud
    from marionette_lang.runtime.skinning import runs

    reach = ROOT / "tests" / "fixtures" / "render" / "reach.mar"
    scene = load_program(reach, Diagnostics())[1]  # type: ignore[index]
    plotter = offscreen_plotter(80, 60)
    try:
        view = SceneView(plotter, scene, style="cloud")
        figure_view = view.figures[0]
        cloud, owner = figure_cloud(figure_view.figure, figure_view.posed.skel)
        light = figure_view.figure.styles.light
        colours = {}
        for frame in (0, 5):
            view.show(frame)
            received = lambert(cloud.normals, runs(owner), light_in_joints(figure_view.world[frame], light), light,
                               out=np.empty(len(owner)))
            want = to_bytes(linear_to_srgb(cloud.colors * np.asarray(light.colour) * received[:, None]))
            got = np.asarray(figure_view.mesh.point_data["rgb"])
            assert np.abs(got.astype(int) - want.astype(int)).max() <= 1
            colours[frame] = got.copy()
        assert (colours[0] != colours[5]).any(axis=1).mean() > 0.05
    finally:
        plotter.close()
