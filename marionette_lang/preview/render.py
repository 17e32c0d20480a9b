"""Offscreen frames through OpenImageIO, for `marionette render FILE -o 'out/frame.####.png'`
(the command is commands/render.py; this module takes the compiled scene and plain options).

Everything the command line asks for is checked first (output path, size, frames, camera,
sheet) together with the compile, and all problems are reported in one run; only then is a
plotter made. Each image is written to a temporary file beside its target and renamed into
place, so a failed run leaves no half-written image (frames finished before a failure stay).
See docs/render.md.
"""

from __future__ import annotations

import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marionette_lang import __version__
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit
from marionette_lang.core.ir import Scene
from marionette_lang.core.names import did_you_mean
from marionette_lang.core.outputs import create_folders, folders_to_create
from marionette_lang.preview.images import FORMATS, ImageWriteError, image_format

MAX_SIZE = 8192  # --size: each side at most this many pixels
ALL_CAMERAS = "all"  # --camera all: every camera of the scene, tiled in each frame
MAX_SHEET_SIDE = 16384  # a contact sheet's width and height at most this
SHEET_GAP = 4  # pixels of background between contact sheet tiles
LABEL_COLOUR = (0.9, 0.9, 0.9)
_HASHES = re.compile(r"#+")
_SIZE = re.compile(r"\s*(\d+)\s*[xX]\s*(\d+)\s*")
_FRAMES = re.compile(r"\s*(-?\d+)\s*(?:\.\.\s*(-?\d+)\s*)?")


@dataclass(frozen=True)
class RenderOptions:
    """What `render` is asked for besides the scene, as typed (checked by `plan`)."""

    output: str  # an image path; a run of `#` is the zero-padded frame number
    size: str = "640x480"  # WxH
    frames: str | None = None  # A..B, default the scene's frames
    style: str | None = None  # stick or cloud, default each figure's own
    camera: str | None = None  # default the scene's first camera; `all` (no camera of that name): every one, tiled
    traces: bool = False
    sheet: int | None = None  # one contact sheet of N frames


@dataclass(frozen=True)
class Output:
    """OUT split around its `#` run: `folder/head####tail`; width 0 when it has none."""

    path: Path
    width: int
    head: str = ""
    tail: str = ""
    folders: tuple[Path, ...] = ()  # missing folders of `path`, outermost first, made before the first image

    def for_frame(self, frame: int) -> Path:
        if self.width == 0:
            return self.path
        return self.path.with_name(f"{self.head}{frame:0{self.width}d}{self.tail}")


@dataclass(frozen=True)
class Plan:
    """What a render run does, fully checked."""

    scene: Scene
    first: int  # --frames A..B (traces span them)
    last: int
    frames: tuple[int, ...]  # the frames drawn: every one of A..B, or a sheet's samples
    width: int
    height: int
    style: str | None
    camera: str | None
    traces: bool
    sheet: int | None  # N tiles, or None for a sequence
    output: Output
    views: tuple[str | None, ...] = (None,)  # the cameras drawn in each frame: several for `--camera all`

    @property
    def tiled(self) -> bool:
        return len(self.views) > 1

    @property
    def view_columns(self) -> int:
        return math.ceil(math.sqrt(len(self.views)))

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of one frame: --size, or with `--camera all` its tiles with SHEET_GAP between."""
        columns = self.view_columns
        rows = math.ceil(len(self.views) / columns)
        return (columns * self.width + (columns - 1) * SHEET_GAP, rows * self.height + (rows - 1) * SHEET_GAP)

    @property
    def columns(self) -> int:
        return math.ceil(math.sqrt(self.sheet)) if self.sheet else 1

    @property
    def rows(self) -> int:
        return math.ceil(self.sheet / self.columns) if self.sheet else 1

    @property
    def sheet_size(self) -> tuple[int, int]:
        """(width, height) of the contact sheet: tiles of --size with SHEET_GAP between them."""
        return (self.columns * self.width + (self.columns - 1) * SHEET_GAP,
                self.rows * self.height + (self.rows - 1) * SHEET_GAP)


def parse_size(text: str, diags: Diagnostics) -> tuple[int, int] | None:
    match = _SIZE.fullmatch(text)
    if match is None:
        diags.error("E065", f"--size `{text}` is not WIDTHxHEIGHT", None, "for example --size 640x480")
        return None
    width, height = int(match.group(1)), int(match.group(2))
    if not (0 < width <= MAX_SIZE and 0 < height <= MAX_SIZE):
        diags.error("E065", f"--size {width}x{height}: each side must lie in 1..{MAX_SIZE} pixels", None,
                    "for example --size 640x480")
        return None
    return width, height


def parse_output(text: str, diags: Diagnostics, sheet: bool) -> Output | None:
    """Check OUT's extension, its `#` run and its folder (by creating and removing a probe file)."""
    path = Path(text)
    ok = True
    if image_format(path) is None:
        suffix = path.suffix if "#" not in path.suffix else ""
        diags.error("E062", f"cannot write `{text}`: unsupported image extension `{suffix or '(none)'}`",
                    None, "write " + ", ".join(sorted(FORMATS)))
        ok = False
    runs = _HASHES.findall(path.name)
    if len(runs) > 1:
        diags.error("E063", f"`{text}` has {len(runs)} runs of `#`; the frame number goes in one", None,
                    "for example out/frame.####.png")
        ok = False
    elif runs and sheet:
        diags.error("E063", f"`{text}`: a contact sheet is one image, so its name takes no `#`", None,
                    "for example -o out/sheet.png")
        ok = False
    folders = folders_to_create(path, text, diags)
    if folders is None:
        return None
    if not runs and path.is_dir():
        diags.error("E061", f"cannot write `{text}`: it is a folder", None, "name an image file inside it")
        return None
    if not ok:
        return None
    if not runs:
        return Output(path, 0, folders=folders)
    match = _HASHES.search(path.name)
    assert match is not None
    return Output(path, len(match.group()), path.name[:match.start()], path.name[match.end():], folders)


def parse_frames(text: str | None, scene: Scene, diags: Diagnostics) -> tuple[int, int] | None:
    if text is None:
        return scene.start, scene.end
    match = _FRAMES.fullmatch(text)
    where = f"scene {scene.name} has frames {scene.start}..{scene.end}"
    if match is None:
        diags.error("E064", f"--frames `{text}` is not A..B", None, f"for example --frames 0..10; {where}")
        return None
    first = int(match.group(1))
    last = int(match.group(2)) if match.group(2) is not None else first
    if first > last:
        diags.error("E064", f"--frames {first}..{last} ends before it starts", None, where)
        return None
    if first < scene.start or last > scene.end:
        diags.error("E064", f"--frames {first}..{last} lies outside the scene's frames", None, where)
        return None
    return first, last


def sheet_frames(first: int, last: int, count: int) -> tuple[int, ...]:
    """`count` frames evenly spaced over first..last, both ends included (distinct when
    count <= last - first + 1, since the spacing is then at least one frame)."""
    if count == 1:
        return (first,)
    return tuple(math.floor(first + k * (last - first) / (count - 1) + 0.5) for k in range(count))


def plan(scene: Scene | None, options: RenderOptions, diags: Diagnostics) -> Plan | None:
    """Check everything the command line asks for; None (with errors in `diags`) if anything is wrong.

    `scene` is the compile's (None when it failed), and `diags` holds its diagnostics already: the
    compile judges its own success by the bag's errors, so it gets the bag first; the options'
    problems follow, so one run reports them all."""
    size = parse_size(options.size, diags)
    sheet = options.sheet
    if sheet is not None and sheet <= 0:
        diags.error("E066", f"--sheet {sheet}: a contact sheet needs at least one frame", None,
                    "for example --sheet 12")
    output = parse_output(options.output, diags, sheet is not None)
    if scene is None:
        return None
    span = parse_frames(options.frames, scene, diags)
    names = tuple(c.name for c in scene.cameras)
    every = options.camera == ALL_CAMERAS and ALL_CAMERAS not in names  # a camera named `all` is just that one
    if every and sheet is not None:
        diags.error("E066", "a contact sheet is drawn through one camera, not `--camera all`", None,
                    "name one camera with --camera, or render frames with `--camera all` and no --sheet")
    if options.camera is not None and not every and options.camera not in names:
        names = [c.name for c in scene.cameras]
        diags.error("E067", f"scene {scene.name} has no camera `{options.camera}`", None,
                    did_you_mean(options.camera, names) or (f"cameras: {', '.join(names)}" if names else
                                                         "add a `camera NAME { ... }` to the scene, or leave out "
                                                         "--camera for the automatic view"))
    if span is None or size is None or output is None or diags.has_errors:
        return None
    first, last = span
    count = last - first + 1
    if sheet is not None:
        if sheet > count:
            diags.error("E066", f"--sheet {sheet}: frames {first}..{last} are only {count}", None,
                        f"ask for at most {count} tiles, or widen --frames")
            return None
        frames = sheet_frames(first, last, sheet)
    else:
        frames = tuple(range(first, last + 1))
        if output.width == 0 and count > 1:
            diags.error("E063", f"`{options.output}` has no `#` for the frame number, and {count} frames are rendered",
                        None, f"write for example `{_suggest(output.path)}`, or render one frame with "
                        f"--frames {first}..{first}")
            return None
    views: tuple[str | None, ...] = (names or (None,)) if every else (options.camera,)
    result = Plan(scene, first, last, frames, size[0], size[1], options.style, views[0], options.traces, sheet,
                  output, views)
    if result.tiled:
        fw, fh = result.frame_size
        if fw > MAX_SHEET_SIDE or fh > MAX_SHEET_SIDE:
            diags.error("E065", f"--camera all tiles {len(views)} views of --size {size[0]}x{size[1]} into a {fw}x{fh} "
                        f"image, over {MAX_SHEET_SIDE} pixels a side", None, "lower --size")
            return None
    if sheet is not None:
        sw, sh = result.sheet_size
        if sw > MAX_SHEET_SIDE or sh > MAX_SHEET_SIDE:
            diags.error("E066", f"--sheet {sheet} at --size {size[0]}x{size[1]} makes a {sw}x{sh} image, over "
                        f"{MAX_SHEET_SIDE} pixels a side", None, "lower --size or the number of tiles")
            return None
    return result


def _suggest(path: Path) -> str:
    return str(path.with_name(f"{path.stem}.####{path.suffix}"))


def _metadata(p: Plan, frame: int | None) -> dict[str, object]:
    data: dict[str, object] = {"Software": f"marionette_lang {__version__}"}
    if frame is None:
        data["ImageDescription"] = f"scene {p.scene.name}: contact sheet of frames {', '.join(map(str, p.frames))}"
    else:
        data["ImageDescription"] = f"scene {p.scene.name}, frame {frame}" + (
            f", cameras {', '.join(v or 'automatic' for v in p.views)}" if p.tiled else "")
        data["marionette:frame"] = frame
    return data


def _progress(total: int, what: str):  # type: ignore[no-untyped-def]
    """A tqdm bar on stderr, shown only when stderr is a terminal, cleared when done."""
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc=what, file=sys.stderr, disable=None, leave=False,
                dynamic_ncols=True)


def _grab(plotter) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Render the plotter and read its pixels back, (H, W, 3) uint8 sRGB."""
    plotter.render()
    return np.asarray(plotter.screenshot(return_img=True))[:, :, :3]


def execute(p: Plan) -> int:
    """Render the plan's frames and write them, making OUT's missing folders first (each one
    reported on stderr); 0, or 1 when a folder cannot be made or an image cannot be written."""
    from marionette_lang.preview.images import write_image

    failure = create_folders(p.output.folders, str(p.output.path), lambda line: print(line, file=sys.stderr))
    if failure is not None:
        print(f"error[E061]: {failure}", file=sys.stderr)
        return Exit.INPUT_ERROR
    from marionette_lang.preview.view import BACKGROUND, SceneView, offscreen_plotter

    plotter = offscreen_plotter(p.width, p.height)
    written: list[Path] = []
    frame = p.frames[0]
    start = time.perf_counter()
    try:
        view = SceneView(plotter, p.scene, style=p.style, camera=p.camera)
        if p.traces:
            view.set_traces(range(p.first, p.last + 1))
        label = None
        if p.sheet is not None or p.tiled:
            label = plotter.add_text(" ", position="upper_left", font_size=max(8, p.height // 24),
                                     color=LABEL_COLOUR, name="frame-label", render=False)
        gap = (np.array([round(c * 255) for c in BACKGROUND], dtype=np.int32) * 2 // 3).astype(np.uint8)
        if p.tiled:
            fw, fh = p.frame_size
            tiled = np.empty((fh, fw, 3), dtype=np.uint8)
            tiled[:] = gap
        if p.sheet is not None:
            sw, sh = p.sheet_size
            sheet = np.empty((sh, sw, 3), dtype=np.uint8)
            sheet[:] = gap  # gaps a little darker than a tile
        with _progress(len(p.frames), p.scene.name) as bar:
            for k, frame in enumerate(p.frames):
                view.show(frame)
                if p.tiled:
                    for t, name in enumerate(p.views):  # posed once, looked at through each camera
                        view.use_camera(name)
                        label.SetText(2, name or "automatic")  # type: ignore[union-attr]
                        row, col = divmod(t, p.view_columns)
                        y, x = row * (p.height + SHEET_GAP), col * (p.width + SHEET_GAP)
                        tiled[y:y + p.height, x:x + p.width] = _grab(plotter)
                    pixels = tiled
                else:
                    if label is not None:
                        label.SetText(2, f"{frame}")  # vtkCornerAnnotation: 2 is the upper left corner
                    pixels = _grab(plotter)
                if p.sheet is None:
                    target = p.output.for_frame(frame)
                    write_image(target, pixels, _metadata(p, frame))
                    written.append(target)
                else:
                    row, col = divmod(k, p.columns)
                    y, x = row * (p.height + SHEET_GAP), col * (p.width + SHEET_GAP)
                    sheet[y:y + p.height, x:x + p.width] = pixels
                bar.update(1)
        if p.sheet is not None:
            write_image(p.output.path, sheet, _metadata(p, None))
            written.append(p.output.path)
    except (ImageWriteError, OSError) as exc:
        target = p.output.path if p.sheet is not None else p.output.for_frame(frame)
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        print(f"error[E068]: cannot write `{target}`: {reason}", file=sys.stderr)
        if written:
            print(f"note: {len(written)} frame{'s' * (len(written) != 1)} written before the failure stay",
                  file=sys.stderr)
        return Exit.INPUT_ERROR
    finally:
        plotter.close()
    seconds = time.perf_counter() - start
    size = f"{p.width}x{p.height}"
    if p.tiled:
        fw, fh = p.frame_size
        size = f"{fw}x{fh}, {len(p.views)} cameras tiled at {size}"
    if p.sheet is not None:
        sw, sh = p.sheet_size
        tiles = f"{len(p.frames)} frame{'s' * (len(p.frames) != 1)}"
        what = (f"wrote {p.output.path} (scene {p.scene.name}: contact sheet of {tiles}, "
                f"{p.columns}x{p.rows} tiles of {size}, {sw}x{sh})")
    elif len(written) == 1:
        what = f"wrote {written[0]} (scene {p.scene.name}: frame {p.frames[0]}, {size})"
    else:
        what = (f"wrote {len(written)} frames {written[0]} .. {written[-1]} (scene {p.scene.name}: "
                f"frames {p.first}..{p.last}, {size}, {len(p.frames) / seconds:.1f} frames/s)")
    print(what, file=sys.stderr)
    return Exit.OK


def render(scene: Scene | None, options: RenderOptions, diags: Diagnostics) -> int:
    """Check the options against the scene, print `diags` (the compile's, then the options'), and
    render: 0, or 1 when anything is wrong or an image cannot be written."""
    checked = plan(scene, options, diags)
    diags.print()
    if checked is None:
        return Exit.INPUT_ERROR
    return execute(checked)


class FrameDrawer:
    """A plan's frames drawn one at a time, in any order, each as `execute` draws it: what a farm
    worker keeps between the frame tasks it is given (marionette_lang.farm.jobs.render)."""

    def __init__(self, p: Plan) -> None:
        from marionette_lang.preview.view import SceneView, offscreen_plotter

        self.plan = p
        self.plotter = offscreen_plotter(p.width, p.height)
        try:
            self.view = SceneView(self.plotter, p.scene, style=p.style, camera=p.camera)
            if p.traces:
                self.view.set_traces(range(p.first, p.last + 1))
        except BaseException:
            self.plotter.close()
            raise

    def write(self, frame: int, target: Path) -> None:
        """Draw `frame` and write it to `target` (atomically, preview.images)."""
        from marionette_lang.preview.images import write_image

        self.view.show(frame)
        self.plotter.render()
        pixels = np.asarray(self.plotter.screenshot(return_img=True))[:, :, :3]
        write_image(target, pixels, _metadata(self.plan, frame))

    def close(self) -> None:
        self.plotter.close()
