"""An interactive PyVista window with a timeline, for `marionette preview FILE [--watch]` (the
command is commands/preview.py; this module is given the file and a function that compiles it).

`PreviewWindow` owns a `pv.Plotter` and a `SceneView` (view.py), and adds the controls: a
timeline slider, play/pause (space, or the button at the lower left) at the scene's fps, joint
names (`n`), stepping (Left/Right, Home/End), back to the scene camera (`c`), and a status line.
Every frame change goes through `SceneView.show`.

Everything is callable without an event loop (`set_frame`, `toggle_play`, `tick`, `reload`,
`apply_pending_reload`, `toggle_labels`), so tests drive an `off_screen=True` window directly.

`--watch`: a `Watcher` thread (watch.py) recompiles on save and queues the result; the GUI
thread applies it from its timer (VTK is not thread-safe). A good compile rebuilds the view but
keeps the camera and the frame; a failed one keeps the old figures and shows the diagnostics in
the window until the file compiles again.

With no display `preview` exits 2 with a message pointing at `marionette render` (docs/preview.md).
"""

from __future__ import annotations

import math
import os
import queue
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import pyvista as pv

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit
from marionette_lang.core.ir import Scene
from marionette_lang.preview.view import FigureView, SceneView
from marionette_lang.preview.watch import Watcher, sources_of

WINDOW_SIZE = (1024, 768)
STATUS_COLOUR = (0.9, 0.9, 0.9)
ERROR_COLOUR = (1.0, 0.45, 0.35)
MAX_DIAGNOSTIC_LINES = 40
OFFSCREEN_WINDOWS = {"vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow"}  # what VTK falls back to with no display
NO_DISPLAY_HINT = "for frames without a display use `marionette render FILE -o 'out/frame.####.png'`"

Recompile = Callable[[], tuple[Scene | None, Diagnostics]]
Load = Callable[[Diagnostics], Scene | None]  # compile the file into the bag given; the scene, or None on errors


@dataclass
class Reload:
    """One recompile's outcome, made off the GUI thread and applied on it."""

    scene: Scene | None
    diags: Diagnostics
    crash: str | None = None  # a traceback when compiling raised (a compiler bug)

    def text(self) -> str:
        """The diagnostics as the window shows them: `Diagnostics.render` of each, errors first."""
        if self.crash is not None:
            return "internal error while recompiling (a bug in marionette_lang):\n" + self.crash
        items = sorted(self.diags.items, key=lambda d: d.severity != "error")
        return "\n".join(self.diags.render(d) for d in items)


def clip_lines(text: str, limit: int = MAX_DIAGNOSTIC_LINES) -> str:
    lines = text.splitlines()
    if len(lines) <= limit:
        return text
    return "\n".join([*lines[:limit], f"... {len(lines) - limit} more lines (see the terminal)"])


class PreviewWindow:
    """A scene in a PyVista window with a timeline; `watch=True` follows its source files."""

    def __init__(self, scene: Scene, *, recompile: Recompile | None = None, root: Path | None = None,
                 files: Iterable[Path] = (), watch: bool = False, off_screen: bool = False,
                 window_size: tuple[int, int] = WINDOW_SIZE, clock: Callable[[], float] = time.monotonic,
                 echo: bool = True):
        self.recompile = recompile
        self.root = Path(root).resolve() if root is not None else None  # the compiled file, always watched
        self.clock = clock
        self.echo = echo  # print each recompile's diagnostics to stderr as well
        self.off_screen = off_screen
        self.plotter = pv.Plotter(off_screen=off_screen, window_size=list(window_size),
                                  title=f"marionette preview: {scene.name}")
        self.scene = scene
        self.playing = False
        self.driver: str | None = None  # what moves the timeline, when not the window's own clock
        self.labels = False
        self.diagnostics = ""  # the text shown for a failed recompile; "" when the last one compiled
        self.reloads = 0  # recompiles applied (good or bad)
        self.pending: queue.Queue[Reload] = queue.Queue()
        self._play_from = (0.0, scene.start)  # (clock time, frame) when play last started
        self._syncing = False  # the slider is being moved by the code, not by the user
        self._timer_id: int | None = None
        self.view, self._view_actors = self._build_view(scene)
        self._status = self.plotter.add_text("", position="upper_left", font_size=11, color=STATUS_COLOUR,
                                             font="courier", name="status")
        self._diag_text = self.plotter.add_text("", position=(0.01, 0.93), viewport=True, font_size=7,
                                                color=ERROR_COLOUR, font="courier", name="diagnostics")
        self._diag_text.prop.justification_vertical = "top"
        self._syncing = True  # PyVista calls the slider back once as it makes it
        self._slider = self.plotter.add_slider_widget(self._on_slider, self._slider_range(scene),
                                                      value=scene.start, title="frame", fmt="%.0f",
                                                      pointa=(0.12, 0.07), pointb=(0.96, 0.07), style="modern",
                                                      interaction_event="always", title_height=0.02,
                                                      tube_width=0.004, slider_width=0.015)
        self._syncing = False
        self._play_button = self.plotter.add_checkbox_button_widget(self._on_play_button, value=False,
                                                                    position=(10, 12), size=28, border_size=3,
                                                                    color_on="green", color_off="grey")
        self.plotter.add_text("play", position=(44, 18), font_size=6, color=STATUS_COLOUR, name="play-label")
        self._keys()
        self.plotter.iren.add_observer("TimerEvent", self._on_timer)
        self.watcher: Watcher | None = None
        if watch:
            if recompile is None:
                raise ValueError("watching needs a recompile function")
            watched = {*files, *([self.root] if self.root is not None else [])}
            self.watcher = Watcher(watched, self._recompile_for_watcher)
            self.watcher.start()
        self.set_frame(scene.start)

    # -- the scene ---------------------------------------------------------------------------

    def _build_view(self, scene: Scene) -> tuple[SceneView, set[str]]:
        """A SceneView and the names of the actors it added or replaced (removed again on a rebuild)."""
        before = dict(self.plotter.renderer.actors)
        view = SceneView(self.plotter, scene)
        return view, {name for name, actor in self.plotter.renderer.actors.items() if before.get(name) is not actor}

    @staticmethod
    def _slider_range(scene: Scene) -> list[float]:
        return [float(scene.start), float(max(scene.end, scene.start + 1))]  # VTK wants min < max

    @property
    def frame(self) -> int:
        return self.view.frame

    @property
    def figures(self) -> list[FigureView]:
        return self.view.figures

    @property
    def status(self) -> str:
        return self._status.GetText(self._status.UpperLeft)

    # -- timeline ----------------------------------------------------------------------------

    def set_frame(self, frame: int) -> int:
        """Pose the scene at `frame` (clamped to the scene's frames); returns the frame shown."""
        self.view.show(int(frame))
        self._syncing = True
        try:
            self._slider.GetRepresentation().SetValue(self.view.frame)
        finally:
            self._syncing = False
        self._update_status()
        self._render()
        return self.view.frame

    def step(self, delta: int) -> int:
        if self.playing:
            self.pause()
        return self.set_frame(self.frame + delta)

    def play(self) -> None:
        if self.playing:
            return
        if self.frame >= self.scene.end:  # at the end, play starts again from the first frame
            self.set_frame(self.scene.start)
        self.playing = True
        self._play_from = (self.clock(), self.frame)
        self._sync_button()
        self._update_status()

    def pause(self) -> None:
        if not self.playing:
            return
        self.playing = False
        self._sync_button()
        self._update_status()

    def toggle_play(self) -> bool:
        """Space and the play button; returns whether it is now playing."""
        self.pause() if self.playing else self.play()
        self._render()
        return self.playing

    def tick(self) -> int:
        """One timer step: apply a queued reload, and while playing show the frame the clock has reached.

        Playback follows the clock at the scene's fps (frames are skipped rather than slowing the
        scene down when drawing is slow) and loops from the last frame back to the first.
        """
        self.apply_pending_reload()
        if self.playing:
            started, first = self._play_from
            count = self.scene.end - self.scene.start + 1
            advanced = math.floor((self.clock() - started) * self.scene.fps + 1e-9)
            target = self.scene.start + (first - self.scene.start + advanced) % count
            if target != self.frame:
                self.set_frame(target)
        return self.frame

    def _on_timer(self, *_args: object) -> None:
        self.tick()

    def _on_slider(self, value: float) -> None:
        if self._syncing:
            return
        if self.playing:
            self.pause()
        self.set_frame(round(value))

    def _on_play_button(self, state: bool) -> None:
        if bool(state) != self.playing:
            self.toggle_play()

    def _sync_button(self) -> None:
        self._play_button.GetRepresentation().SetState(int(self.playing))

    # -- labels, camera, keys ----------------------------------------------------------------

    def toggle_labels(self) -> bool:
        """The `n` key: joint names on or off; returns whether they are shown."""
        self.labels = not self.labels
        self.view.set_joint_labels(self.labels)
        self._render()
        return self.labels

    def reset_camera(self) -> None:
        """The `c` key: back to the scene's camera (or the default view)."""
        self.view.apply_camera()
        self._render()

    def _keys(self) -> None:
        keys: dict[str, Callable[[], object]] = {
            "space": self.toggle_play,
            "n": self.toggle_labels,
            "c": self.reset_camera,
            "Left": lambda: self.step(-1),
            "Right": lambda: self.step(1),
            "Home": lambda: self.step(self.scene.start - self.frame),
            "End": lambda: self.step(self.scene.end - self.frame),
        }
        for key, action in keys.items():
            self.plotter.add_key_event(key, action)

    # -- text --------------------------------------------------------------------------------

    def _update_status(self) -> None:
        s = self.scene
        state = self.driver or ("playing" if self.playing else "paused")
        watch = "  watching" if self.watcher is not None else ""
        broken = "  (last save has errors; showing the previous compile)" if self.diagnostics else ""
        self._status.set_text("upper_left", f"{s.name}  frame {self.frame}  [{s.start}..{s.end}]  "
                                            f"{s.fps:g} fps  {state}{watch}{broken}")

    def show_diagnostics(self, text: str) -> None:
        """Put a failed recompile's diagnostics on screen; "" clears them."""
        self.diagnostics = text
        # VTK's text renderer reads `|` as a column break; the broken bar draws the same gutter.
        self._diag_text.input = clip_lines(text).replace("|", "\u00a6") if text else ""
        self._update_status()
        self._render()

    @property
    def diagnostics_text(self) -> str:
        """What the diagnostics text actor holds now."""
        return self._diag_text.input or ""

    # -- reloading ---------------------------------------------------------------------------

    def _compile(self) -> Reload:
        assert self.recompile is not None
        try:
            scene, diags = self.recompile()
        except Exception:
            return Reload(None, Diagnostics(), traceback.format_exc())
        return Reload(scene, diags)

    def _recompile_for_watcher(self) -> set[Path]:
        """Runs on the watcher thread: compile (no VTK here), queue the outcome, name the files to watch."""
        result = self._compile()
        self.pending.put(result)
        assert self.watcher is not None
        if result.crash is not None:
            return self.watcher.files
        found = {Path(p).resolve() for p in result.diags.sources}
        if result.scene is None:  # keep watching a file a broken compile could not read (moved, mid-save)
            found |= self.watcher.files
        return found | {self.root} if self.root is not None else found

    def reload(self) -> bool:
        """Recompile now, on this thread, and apply the outcome; True when it compiled."""
        if self.recompile is None:
            raise ValueError("this window has no recompile function")
        return self.apply(self._compile())

    def apply_pending_reload(self) -> bool:
        """Apply the newest queued recompile, if any (older ones are superseded); True if one was applied."""
        latest: Reload | None = None
        while True:
            try:
                latest = self.pending.get_nowait()
            except queue.Empty:
                break
        if latest is None:
            return False
        self.apply(latest)
        return True

    def apply(self, result: Reload) -> bool:
        """Show a recompile: rebuild on success (keeping camera and frame), else show its diagnostics."""
        self.reloads += 1
        if self.echo:
            if result.crash is not None:
                print(result.text(), file=sys.stderr)
            else:
                result.diags.print()
        if result.scene is None:
            self.show_diagnostics(result.text())
            return False
        try:
            self.rebuild(result.scene)
        except Exception:
            self.show_diagnostics(Reload(None, Diagnostics(), traceback.format_exc()).text())
            return False
        self.show_diagnostics("")
        return True

    def rebuild(self, scene: Scene) -> None:
        """Replace the figures with `scene`'s, keeping the camera, the frame (clamped) and the labels.

        SceneView poses every frame before it draws anything, so if posing fails the old figures stay.
        """
        camera = self.plotter.camera
        kept = (camera.position, camera.focal_point, camera.up, camera.view_angle, camera.clipping_range)
        frame = self.frame
        view, actors = self._build_view(scene)
        self.view.set_joint_labels(False)
        for name in self._view_actors - actors:  # figures the new scene no longer has
            self.plotter.remove_actor(name, render=False)
        self.view, self._view_actors, self.scene = view, actors, scene
        camera.position, camera.focal_point, camera.up, camera.view_angle, camera.clipping_range = kept
        rep = self._slider.GetRepresentation()
        low, high = self._slider_range(scene)
        rep.SetMinimumValue(low)
        rep.SetMaximumValue(high)
        if self.labels:
            self.view.set_joint_labels(True)
        self.set_frame(min(max(frame, scene.start), scene.end))
        if self.playing:
            self._play_from = (self.clock(), self.frame)

    # -- window ------------------------------------------------------------------------------

    def _render(self) -> None:
        self.plotter.render()

    def screenshot(self):
        """The window's pixels now (H, W, 3)."""
        return self.plotter.screenshot(return_img=True)

    def onscreen_problem(self) -> str | None:
        """Why this window cannot open on screen, or None: VTK falls back to an offscreen window."""
        kind = self.plotter.ren_win.GetClassName()
        if kind in OFFSCREEN_WINDOWS:
            return f"cannot open a window: no usable display (VTK fell back to {kind})"
        return None

    def show(self) -> None:
        """Open the interactive window and run until it is closed."""
        self._timer_id = self.plotter.iren.create_timer(max(10, round(1000 / max(self.scene.fps, 1.0))))
        self.plotter.show(title=f"marionette preview: {self.scene.name}", auto_close=False)

    def close(self) -> None:
        if self.watcher is not None:
            self.watcher.stop()
        self.plotter.close()


def display_problem() -> str | None:
    """Why no window can open here, or None. On Linux and the BSDs VTK's windows need X (`DISPLAY`)."""
    if sys.platform in ("win32", "darwin"):
        return None
    if not os.environ.get("DISPLAY"):
        return "cannot open a window: no display (DISPLAY is not set)"
    return None


def open_preview(file: Path, load: Load, *, watch: bool = False, off_screen: bool = False, echo: bool = True,
                 **options: object) -> tuple[PreviewWindow | None, Diagnostics]:
    """Compile `file` with `load` and open a window on its scene (`watch` follows its files,
    compiling each time with `load`).

    Returns (None, diagnostics) when the first compile fails: with nothing to show yet, preview
    exits 1 even under --watch.
    """

    def recompile() -> tuple[Scene | None, Diagnostics]:
        diags = Diagnostics()
        return load(diags), diags

    scene, diags = recompile()
    if scene is None:
        return None, diags
    window = PreviewWindow(scene, recompile=recompile, root=file, files=sources_of(file, diags.sources),
                           watch=watch, off_screen=off_screen, echo=echo, **options)  # type: ignore[arg-type]
    return window, diags


def preview(file: Path, load: Load, *, watch: bool = False) -> int:
    """The window until it is closed: 0, or 1 for input errors, 2 with no display."""
    problem = display_problem()
    if problem is not None:
        print(f"marionette: error: {problem}; {NO_DISPLAY_HINT}", file=sys.stderr)
        return Exit.USAGE
    window, diags = open_preview(file, load, watch=watch)
    diags.print()
    if window is None:
        return Exit.INPUT_ERROR
    try:
        problem = window.onscreen_problem()
        if problem is not None:
            print(f"marionette: error: {problem}; {NO_DISPLAY_HINT}", file=sys.stderr)
            return Exit.USAGE
        window.show()
    finally:
        window.close()
    return Exit.OK
