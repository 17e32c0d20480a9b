"""`marionette record --scene --preview`: the scene's other figures played on the take's clock
(`wire.sync.SceneClock`) with the count-in over them, in a window or, with no display, rendered
offscreen into a folder of frames (docs/recording.md, "In context, in sync")."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from marionette_lang.core.ir import Figure
from marionette_lang.tracking.solving.live_preview import LIVE_COLOUR, LiveFigure
from marionette_lang.tracking.solving.live_take import LiveTake
from marionette_lang.tracking.wire.sync import SceneClock

FRAMES_RATE = 2.0  # offscreen frames a second: enough to check a take by, little of the CPUs the solve needs
FRAMES_SIZE = (480, 360)
FRAME_NAME = "frame.{:06d}.png"
REC_COLOUR = (1.0, 0.35, 0.3)  # numbered by take frame, so the folder sorts in time


class InContext:
    """A preview window's timeline following the take: each timer event shows the scene frame of the
    newest take frame (held at the scene's first frame during a pre-roll before it, at its last
    after it; a scrub is undone at the next event), and the count-in in large type at its centre."""

    def __init__(self, window: Any, clock: SceneClock):
        self.window, self.clock = window, clock
        plotter = window.plotter
        self.text = plotter.add_text("", position="upper_edge", font_size=28, color=LIVE_COLOUR, font="courier",
                                     name="count-in")  # the seconds left, large
        self.rec = plotter.add_text("", position="lower_right", font_size=11, color=REC_COLOUR, font="courier",
                                    name="rec")  # then, small and out of the way
        self.shown = ""
        window.driver = "following the take"  # the status line's state: neither playing nor paused
        window.plotter.iren.add_observer("TimerEvent", self.update)

    def caption(self, k: int | None = None) -> str:
        """What the centre says at take frame k (the newest by default)."""
        k = self.clock.take_frame if k is None else k
        if k is None:
            return "waiting for the tracker"
        left = math.ceil(self.clock.counting_at(k) - 1e-9)
        return f"{left}" if left > 0 else f"REC {self.clock.figure}"

    def update(self, *_args: object) -> bool:
        """The timer's event: follow the take's newest frame."""
        return self.show(self.clock.take_frame)

    def show(self, k: int | None) -> bool:
        """The scene at take frame k; True when the frame or the caption changed."""
        if self.window.playing:  # the window's own clock (space, the play button) would fight the take's
            self.window.pause()
        caption, frame = self.caption(k), self.clock.frame_of(k)
        target = None if frame is None else math.floor(frame + 1e-9)
        moved = target is not None and min(max(target, self.window.scene.start), self.window.scene.end) != \
            self.window.frame
        if moved:
            self.window.set_frame(target)
        changed = caption != self.shown
        if changed:
            counting = caption.isdigit() or k is None
            self.text.set_text("upper_edge", caption if counting else "")
            self.rec.set_text("lower_right", "" if counting else caption)
            self.shown = caption
            self.window.plotter.render()
        return moved or changed


class PreviewFrames:
    """--preview with no display: the window's view, with the performed figure and the count-in,
    rendered offscreen every 1 / FRAMES_RATE seconds while the take advances, into `folder` as
    `frame.NNNNNN.png` (NNNNNN: the take frame), each image carrying its scene and take frame as
    metadata (`marionette:scene_frame`, `marionette:take_frame`). A failure to write is reported
    once and ends the preview, never the take."""

    def __init__(self, window: Any, figure: Figure, take: LiveTake, clock: SceneClock, folder: Path,
                 say: Callable[[str], None]):
        self.window, self.clock, self.folder, self.say = window, clock, folder, say
        self.live = LiveFigure(window, figure, take)
        self.context = InContext(window, clock)
        self.written: list[Path] = []
        self.last: int | None = None
        self.broken = False

    def step(self) -> Path | None:
        """Pose everything at the take's newest frame and write it, if the take moved since the last."""
        k = self.clock.take_frame
        if self.broken or k is None or k == self.last:
            return None
        from marionette_lang.preview.images import ImageWriteError, write_image

        self.live.update()
        self.context.show(k)  # this k throughout: the clock moves on meanwhile
        target = self.folder / FRAME_NAME.format(k)
        try:
            self.window.plotter.render()
            pixels = self.window.screenshot()[:, :, :3]
            # as text: PNG keeps only text chunks (an int attribute is dropped without a word)
            write_image(target, pixels, {
                "ImageDescription": f"scene {self.clock.scene}, frame {self.window.frame}: take frame {k}",
                "marionette:scene": self.clock.scene, "marionette:take_frame": str(k),
                "marionette:scene_frame": str(self.window.frame),
                "marionette:count_in": f"{self.clock.counting_at(k):.3f}"})
        except (ImageWriteError, OSError, RuntimeError, ValueError) as exc:
            self.broken = True
            self.say(f"--preview: cannot write `{target}` ({exc}); recording on without the preview")
            return None
        self.last = k
        self.written.append(target)
        return target

    def run(self, recording: Callable[[], bool]) -> None:
        """Step every 1 / FRAMES_RATE seconds while `recording()`, then once more for the last frame."""
        while recording():
            began = time.monotonic()
            self.step()
            time.sleep(max(0.0, 1 / FRAMES_RATE - (time.monotonic() - began)))
        self.step()


def offscreen_window(scene: Any) -> tuple[Any, str | None]:
    """A PreviewWindow rendering into memory (preview.view.offscreen_plotter's EGL choice), or None
    and why VTK cannot render here at all."""
    import os

    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        from marionette_lang.preview.window import PreviewWindow

        window = PreviewWindow(scene, off_screen=True, window_size=FRAMES_SIZE, echo=False)
        window.plotter.render_window.SetMultiSamples(0)
        window.screenshot()  # the first render is where a missing OpenGL shows
    except Exception as exc:  # VTK without EGL or OSMesa, a broken driver: no frames, the take goes on
        return None, f"{type(exc).__name__}: {exc}"
    return window, None
