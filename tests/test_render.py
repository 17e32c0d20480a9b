"""`marionette render`: real offscreen renders, read back with OpenImageIO (no mocks).

The scene is tests/fixtures/render/reach.mar: one figure moving over frames 0..5 and holding
over 5..9, at 160x120 so the whole file runs in seconds. Goldens live in tests/golden/;
after an intended change to how figures are drawn, rewrite them with

    .venv/bin/python -m tests.test_render

and look at the new images before committing them.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main

oiio = pytest.importorskip("OpenImageIO")
pytest.importorskip("pyvista")

from marionette_lang.preview.colour import srgb_to_linear  # noqa: E402
from marionette_lang.preview.view import BACKGROUND, GRID_COLOUR  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
REACH = ROOT / "tests" / "fixtures" / "render" / "reach.mar"
GOLDEN = ROOT / "tests" / "golden"
SIZE = (160, 120)
GOLDEN_FRAME = 3
GOLDEN_TOLERANCE = 2.0  # mean absolute difference, in 8-bit levels (2/255)


def read8(path: Path) -> np.ndarray:
    """Pixels (H, W, C) as 8-bit levels, whatever the file holds (the camera, light and view tests)."""
    image = oiio.ImageInput.open(str(path))
    assert image is not None, oiio.geterror()
    try:
        return np.asarray(image.read_image(oiio.UINT8))
    finally:
        image.close()


def read(path: Path) -> tuple[np.ndarray, object]:
    """Pixels (H, W, C) in the file's own type, and its ImageSpec."""
    image = oiio.ImageInput.open(str(path))
    assert image is not None, oiio.geterror()
    try:
        spec = image.spec()
        pixels = image.read_image(spec.format)
    finally:
        image.close()
    return np.asarray(pixels), spec


def render(*argv: str) -> int:
    return main(["render", *argv])


def render_reach(out: Path, *extra: str, size: tuple[int, int] = SIZE) -> int:
    return render(str(REACH), "-o", str(out), "--size", f"{size[0]}x{size[1]}", *extra)


def figure_mask(pixels: np.ndarray) -> np.ndarray:
    """Pixels that are neither background nor ground grid."""
    rgb = pixels[:, :, :3].astype(np.int32)
    def far_from(colour: tuple[float, float, float]) -> np.ndarray:
        ref = np.round(np.array(colour) * 255).astype(np.int32)
        return np.abs(rgb - ref).max(axis=2) > 24

    return far_from(BACKGROUND) & far_from(GRID_COLOUR)


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture(scope="module")
def frames(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    """Frames 0..9 of the scene in each style, rendered once for the tests that read them."""
    out: dict[str, list[Path]] = {}
    for style in ("stick", "cloud"):
        folder = tmp_path_factory.mktemp(style)
        assert render_reach(folder / "f.####.png", "--style", style) == 0
        out[style] = [folder / f"f.{n:04d}.png" for n in range(10)]
    return out


# --- what comes out ---------------------------------------------------------------------------

def test_size_channels_and_type(frames: dict[str, list[Path]]) -> None:
    for paths in frames.values():
        assert sorted(p.name for p in paths[0].parent.iterdir()) == [p.name for p in paths]
        pixels, spec = read(paths[0])
        assert (spec.width, spec.height, spec.nchannels) == (*SIZE, 3)
        assert spec.format == oiio.UINT8
        assert pixels.shape == (SIZE[1], SIZE[0], 3)
        assert spec.getattribute("oiio:ColorSpace") == "srgb_rec709_scene"


@pytest.mark.parametrize("style", ["stick", "cloud"])
def test_the_figure_is_inside_the_frame(frames: dict[str, list[Path]], style: str) -> None:
    for path in frames[style]:
        mask = figure_mask(read(path)[0])
        ys, xs = np.nonzero(mask)
        assert mask.sum() > 150, f"{path.name}: hardly any figure pixels"
        width, height = SIZE
        # well inside: a margin of 8% of the image on every side
        assert xs.min() > 0.08 * width and xs.max() < 0.92 * width, (path.name, xs.min(), xs.max())
        assert ys.min() > 0.08 * height and ys.max() < 0.92 * height, (path.name, ys.min(), ys.max())


@pytest.mark.parametrize("style", ["stick", "cloud"])
def test_frames_differ_where_the_figure_moves_and_hold_where_it_holds(
        frames: dict[str, list[Path]], style: str) -> None:
    images = [read(p)[0] for p in frames[style]]
    for a, b in itertools.pairwise(images[:6]):  # frames 0..5 move
        assert np.any(a != b)
    assert np.abs(images[0].astype(int) - images[5].astype(int)).sum() > 1000
    for later in images[6:]:  # frames 5..9 hold the same pose
        assert np.array_equal(images[5], later)


def golden_path(style: str) -> Path:
    return GOLDEN / f"reach.{style}.png"


def render_golden(style: str, out: Path) -> Path:
    path = out / f"reach.{style}.png"
    assert render_reach(path, "--style", style, "--frames", f"{GOLDEN_FRAME}..{GOLDEN_FRAME}") == 0
    return path


@pytest.mark.parametrize("style", ["stick", "cloud"])
def test_matches_the_golden_image(tmp_path: Path, style: str) -> None:
    golden = golden_path(style)
    assert golden.is_file(), f"missing {golden}; write it with `python -m tests.test_render`"
    got = read(render_golden(style, tmp_path))[0].astype(np.float64)
    want = read(golden)[0].astype(np.float64)
    assert got.shape == want.shape
    difference = float(np.abs(got - want).mean())
    assert difference < GOLDEN_TOLERANCE, f"{style}: mean absolute difference {difference:.2f} levels"


def test_exr_is_linear_float(tmp_path: Path) -> None:
    assert render_reach(tmp_path / "f.exr", "--frames", "3") == 0
    assert render_reach(tmp_path / "f.png", "--frames", "3") == 0
    linear, spec = read(tmp_path / "f.exr")
    assert spec.format == oiio.FLOAT and spec.nchannels == 3 and (spec.width, spec.height) == SIZE
    assert linear.dtype == np.float32
    encoded, _ = read(tmp_path / "f.png")
    np.testing.assert_allclose(linear, srgb_to_linear(encoded / 255.0), atol=1e-6)
    # the background is dark in linear light: much darker than its sRGB code value
    background = linear[0, 0]
    np.testing.assert_allclose(background, srgb_to_linear(np.round(np.array(BACKGROUND) * 255) / 255), atol=1e-6)
    assert background.max() < 0.5 * BACKGROUND[2]


@pytest.mark.parametrize("ext", [".tif", ".jpg"])
def test_other_formats(tmp_path: Path, ext: str) -> None:
    assert render_reach(tmp_path / f"f{ext}", "--frames", "3") == 0
    pixels, spec = read(tmp_path / f"f{ext}")
    assert (spec.width, spec.height, spec.nchannels, spec.format) == (*SIZE, 3, oiio.UINT8)
    assert figure_mask(pixels).sum() > 150


def test_frame_numbers_are_padded_to_the_run_of_hashes(tmp_path: Path) -> None:
    assert render_reach(tmp_path / "a.##.png", "--frames", "8..9", size=(40, 30)) == 0
    assert render_reach(tmp_path / "b_######.jpg", "--frames", "9..9", size=(40, 30)) == 0
    assert render_reach(tmp_path / "c.png", "--frames", "7", size=(40, 30)) == 0  # one frame: no # needed
    assert leftovers(tmp_path) == ["a.08.png", "a.09.png", "b_000009.jpg", "c.png"]


def test_sheet_writes_one_image_of_the_right_size(tmp_path: Path) -> None:
    assert render_reach(tmp_path / "sheet.png", "--sheet", "5") == 0
    assert leftovers(tmp_path) == ["sheet.png"]
    pixels, spec = read(tmp_path / "sheet.png")
    # 5 tiles: 3 columns, 2 rows, 4 pixels between tiles
    assert (spec.width, spec.height) == (3 * 160 + 2 * 4, 2 * 120 + 4)
    tiles = [pixels[r * 124:r * 124 + 120, c * 164:c * 164 + 160] for r in range(2) for c in range(3)]
    for tile in tiles[:5]:
        assert figure_mask(tile).sum() > 150
    assert figure_mask(tiles[5]).sum() == 0  # the sixth place is empty
    assert not np.array_equal(tiles[0], tiles[2])  # frames 0 and 5 differ


def test_traces_change_the_image(tmp_path: Path) -> None:
    assert render_reach(tmp_path / "plain.png", "--frames", "5") == 0
    assert render_reach(tmp_path / "traced.####.png", "--frames", "0..5", "--traces") == 0
    plain = read(tmp_path / "plain.png")[0]
    traced = read(tmp_path / "traced.0005.png")[0]
    changed = np.any(plain != traced, axis=2)
    assert changed.sum() > 50
    # the traces are drawn in their own colour
    trace = np.round(np.array((0.35, 0.75, 1.0)) * 255).astype(int)
    assert (np.abs(traced.astype(int) - trace).max(axis=2) < 40).sum() > 20


def test_camera_option_picks_a_camera(tmp_path: Path) -> None:
    assert render_reach(tmp_path / "front.png", "--frames", "3") == 0
    assert render_reach(tmp_path / "above.png", "--frames", "3", "--camera", "above") == 0
    assert not np.array_equal(read(tmp_path / "front.png")[0], read(tmp_path / "above.png")[0])


def test_renders_with_no_display_and_no_progress_bar_off_a_terminal(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    run = subprocess.run([sys.executable, "-m", "marionette_lang", "render", str(REACH), "-o",
                          str(tmp_path / "f.#.png"), "--frames", "0..2", "--size", "64x48"],
                         capture_output=True, text=True, env=env, check=False)
    assert run.returncode == 0, run.stderr
    assert leftovers(tmp_path) == ["f.0.png", "f.1.png", "f.2.png"]
    # stderr is a pipe: no bar, no VTK warnings, just the summary line
    assert run.stderr.strip().splitlines() == [run.stderr.strip()]
    assert run.stderr.startswith("wrote 3 frames")


# --- bad input: exit 1, a clear message, nothing written ---------------------------------------

STYLE_SCENE = """marionette 1
use std.human
scene s {{
  frames 0..2
  figure ann : female_50 {{ style cloud {{ {options} }} }}
}}
"""


@pytest.mark.parametrize(("options", "extra", "code", "words"), [
    ("pointz 200", (), "E072", "did you mean `points`"),
    ("points -5", (), "E070", "cannot be negative"),
    ("points 5000", ("--max-points", "1000"), "E071", "over the cap of 1000"),
])
def test_bad_styles_are_reported_before_rendering(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  options: str, extra: tuple[str, ...], code: str, words: str) -> None:
    src = tmp_path / "s.mar"
    src.write_text(STYLE_SCENE.format(options=options), encoding="utf-8")
    out = tmp_path / "out"
    out.mkdir()
    assert render(str(src), "-o", str(out / "f.####.png"), *extra) == 1
    err = capsys.readouterr().err
    assert "s.mar:5:" in err and f"error[{code}]" in err and words in err, err
    assert leftovers(out) == []


def unwritable_folder(tmp_path: Path) -> Path:
    if os.geteuid() == 0:  # root writes anywhere a mode allows nothing; /proc takes no files
        return Path("/proc")
    folder = tmp_path / "locked"
    folder.mkdir(mode=0o500)
    return folder


@pytest.mark.parametrize(("out", "extra", "code", "words"), [
    ("UNWRITABLE/f.####.png", (), "E061", "not writable"),
    ("UNWRITABLE/new/f.####.png", (), "E061", "cannot be created"),
    ("a_file/new/f.####.png", (), "E061", "is a file, not a folder"),
    ("missing/f.####.png", ("--size", "0x120"), "E065", "must lie in 1..8192"),
    ("f.####.bmp", (), "E062", "unsupported image extension `.bmp`"),
    ("f.####", (), "E062", "unsupported image extension `(none)`"),
    ("f.png", (), "E063", "no `#` for the frame number, and 10 frames"),
    ("f.##.##.png", (), "E063", "2 runs of `#`"),
    ("sheet.####.png", ("--sheet", "4"), "E063", "contact sheet is one image"),
    ("f.####.png", ("--frames", "5..12"), "E064", "outside the scene's frames"),
    ("f.####.png", ("--frames=-1..3",), "E064", "outside the scene's frames"),
    ("f.####.png", ("--frames", "6..2"), "E064", "ends before it starts"),
    ("f.####.png", ("--frames", "0-3"), "E064", "is not A..B"),
    ("f.####.png", ("--size", "0x120"), "E065", "must lie in 1..8192"),
    ("f.####.png", ("--size", "9000x100"), "E065", "must lie in 1..8192"),
    ("f.####.png", ("--size", "big"), "E065", "is not WIDTHxHEIGHT"),
    ("sheet.png", ("--sheet", "0"), "E066", "at least one frame"),
    ("sheet.png", ("--sheet", "-3"), "E066", "at least one frame"),
    ("sheet.png", ("--sheet", "11"), "E066", "only 10"),
    ("sheet.png", ("--sheet", "9", "--size", "8000x100"), "E066", "over 16384 pixels"),
    ("f.####.png", ("--camera", "fornt"), "E067", "did you mean `front`"),
])
def test_bad_arguments_exit_1_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                              out: str, extra: tuple[str, ...], code: str, words: str) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "a_file").write_text("not a folder", encoding="utf-8")
    target = out.replace("UNWRITABLE", str(unwritable_folder(tmp_path)))
    target_path = Path(target) if target.startswith("/") else folder / target
    before = leftovers(target_path.parent) if target_path.parent.is_dir() else []
    assert render(str(REACH), "-o", str(target_path), *extra) == 1
    err = capsys.readouterr().err
    assert f"error[{code}]" in err and words in err, err
    assert "wrote" not in err
    assert leftovers(folder) == ["a_file"]  # no folder made, no image written
    if target_path.parent.is_dir() and target_path.parent != Path("/proc"):  # /proc changes as processes come and go
        assert leftovers(target_path.parent) == before


def test_missing_output_folders_are_created_and_reported(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "renders" / "walk" / "f.####.png"
    assert render_reach(target, "--frames", "0..1", size=(40, 30)) == 0
    err = capsys.readouterr().err
    assert f"created folder `{tmp_path / 'renders'}`" in err and f"created folder `{tmp_path / 'renders' / 'walk'}`" \
        in err, err
    assert leftovers(target.parent) == ["f.0000.png", "f.0001.png"]
    assert render_reach(target, "--frames", "0", size=(40, 30)) == 0  # a second run: nothing to create
    assert "created folder" not in capsys.readouterr().err
    sheet = tmp_path / "sheets" / "s.png"
    assert render_reach(sheet, "--sheet", "2", size=(40, 30)) == 0
    assert leftovers(sheet.parent) == ["s.png"]


def test_all_problems_are_reported_together(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert render(str(REACH), "-o", str(tmp_path / "f.bmp"), "--size", "0x0", "--frames", "3..99",
                  "--camera", "nope") == 1
    err = capsys.readouterr().err
    for code in ("E062", "E065", "E064", "E067"):
        assert f"error[{code}]" in err, err
    assert leftovers(tmp_path) == []


def test_an_output_that_is_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x.png").mkdir()
    assert render_reach(tmp_path / "x.png", "--frames", "1") == 1
    assert "error[E061]" in capsys.readouterr().err


def test_a_frame_that_cannot_be_written_stops_the_run_cleanly(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f.2.png").mkdir()  # frame 2's name is taken by a folder
    assert render_reach(tmp_path / "f.#.png", "--frames", "0..4", size=(40, 30)) == 1
    err = capsys.readouterr().err
    assert "error[E068]: cannot write" in err and "f.2.png" in err and "2 frames written before" in err, err
    assert leftovers(tmp_path) == ["f.0.png", "f.1.png", "f.2.png"]  # no temporary file left behind
    assert (tmp_path / "f.2.png").is_dir()


def test_empty_clouds_and_empty_scenes_render(tmp_path: Path) -> None:
    src = tmp_path / "s.mar"
    src.write_text(STYLE_SCENE.format(options="points 0"), encoding="utf-8")
    assert render(str(src), "-o", str(tmp_path / "cloud.#.png"), "--size", "40x30", "--style", "cloud") == 0
    assert render(str(src), "-o", str(tmp_path / "traced.png"), "--size", "40x30", "--style", "cloud",
                  "--frames", "1", "--traces") == 0
    empty = tmp_path / "empty.mar"
    empty.write_text("marionette 1\nscene s { frames 0..2 }\n", encoding="utf-8")
    assert render(str(empty), "-o", str(tmp_path / "empty.png"), "--size", "40x30", "--sheet", "2") == 0
    assert leftovers(tmp_path) == ["cloud.0.png", "cloud.1.png", "cloud.2.png", "empty.mar", "empty.png", "s.mar",
                                   "traced.png"]
    assert figure_mask(read(tmp_path / "cloud.1.png")[0]).sum() == 0


def test_a_bad_style_choice_is_usage(tmp_path: Path) -> None:
    assert render_reach(tmp_path / "f.png", "--style", "blob") == 2


def regenerate() -> None:
    """Rewrite the golden images from the current renderer (`python -m tests.test_render`)."""
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for style in ("stick", "cloud"):
        target = golden_path(style)
        assert render_reach(target, "--style", style, "--frames", f"{GOLDEN_FRAME}..{GOLDEN_FRAME}") == 0
        print(f"rewrote {target.relative_to(ROOT)}")


if __name__ == "__main__":
    regenerate()
