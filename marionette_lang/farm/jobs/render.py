"""`marionette render ... --workers N` / `--cluster ADDRESS`: one task per frame.

What travels with a task is its frame number and the render's options (the source's path among
them); each worker compiles the scene from the shared source once and keeps the plotter
(preview.render.FrameDrawer) for the next frame of the same render, so the cost of a task is one
frame's drawing and writing. A frame's inputs are the source, every file it `use`s and every
take, recording and rig the compile reads, found by recording what the compile opens
(core.inputs.recorded_inputs): an edit to any of them renders every frame again.
"""

from __future__ import annotations

import json
import os
import threading
from dataclasses import dataclass
from pathlib import Path

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit
from marionette_lang.farm.cluster import Where
from marionette_lang.farm.jobs.text import diagnostics_text
from marionette_lang.farm.run import run_tasks
from marionette_lang.farm.tasks import Digests, Outcome, Task, TaskFailed
from marionette_lang.preview.render import FrameDrawer, Plan, RenderOptions


@dataclass(frozen=True)
class RenderSource:
    """The render, as every frame task carries it."""

    file: str  # absolute
    scene: str
    clamp: bool
    memory_budget: int | None
    max_points: int | None
    allow_outside_root: bool
    options: RenderOptions  # its output an absolute pattern
    inputs: str  # the digest of the files the client's compile read: keys a worker's cache

    def settings(self, frame: int, span: tuple[int, int]) -> str:
        o = self.options
        return json.dumps({"command": "render", "file": self.file, "scene": self.scene, "clamp": self.clamp,
                           "memory_budget": self.memory_budget, "max_points": self.max_points,
                           "allow_outside_root": self.allow_outside_root, "size": o.size, "style": o.style,
                           "camera": o.camera, "traces": list(span) if o.traces else None, "frame": frame},
                          sort_keys=True)


# Per worker process: the render last drawn, (RenderSource, FrameDrawer, its input files). Dask's
# executor threads come and go, so the drawer is the process's, drawn under the lock (one thread
# at a time: VTK's plotter is not for several; workers should run one thread, docs/farm.md).
_held: list[tuple[RenderSource, FrameDrawer, frozenset[Path]]] = []
_lock = threading.Lock()


def _drawer(source: RenderSource) -> tuple[FrameDrawer, frozenset[Path]]:
    if _held and _held[0][0] == source:
        return _held[0][1], _held[0][2]
    while _held:
        _held.pop()[1].close()
    from marionette_lang.compiler import load_program
    from marionette_lang.core.inputs import recorded_inputs
    from marionette_lang.preview.render import plan
    from marionette_lang.tracking import RECORDINGS

    diags = Diagnostics()
    with recorded_inputs() as opened:
        loaded = load_program(Path(source.file), diags, scene=source.scene, clamp=source.clamp,
                              memory_budget=source.memory_budget, max_points=source.max_points,
                              allow_outside_root=source.allow_outside_root, recordings=RECORDINGS)
    checked = plan(None if loaded is None else loaded[1], source.options, diags)
    if checked is None:
        raise TaskFailed(diagnostics_text(diags))
    drawer = FrameDrawer(checked)
    _held.append((source, drawer, frozenset(opened)))
    return drawer, frozenset(opened)


@dataclass(frozen=True)
class RenderFrame:
    source: RenderSource
    frame: int

    def __call__(self, staged: Path) -> Outcome:
        from marionette_lang.preview.images import ImageWriteError

        try:
            with _lock:
                drawer, inputs = _drawer(self.source)
                drawer.write(self.frame, staged)
        except (ImageWriteError, OSError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise TaskFailed(f"error[E068]: cannot write frame {self.frame}: {reason}") from None
        return Outcome(inputs=inputs)


def frame_tasks(p: Plan, file: Path, options: RenderOptions, limits: tuple[bool, int | None, int | None, bool],
                inputs: set[Path]) -> list[Task]:
    """A task per frame of a checked sequence plan (not a sheet: that is one image).
    `limits`: clamp, memory budget, max points, allow outside root."""
    clamp, budget, points, outside = limits
    files = tuple(sorted(inputs))
    pattern = os.path.abspath(options.output)
    absolute = RenderOptions(pattern, size=f"{p.width}x{p.height}", frames=f"{p.first}..{p.last}",
                             style=options.style, camera=options.camera, traces=options.traces)
    digests = Digests().all(files)
    source = RenderSource(os.path.abspath(file), p.scene.name, clamp, budget, points, outside, absolute,
                          json.dumps(digests, sort_keys=True))
    return [Task(f"frame {frame}", Path(os.path.abspath(p.output.for_frame(frame))), RenderFrame(source, frame),
                 source.settings(frame, (p.first, p.last)), files) for frame in p.frames]


def render_on_farm(p: Plan, file: Path, options: RenderOptions,
                   limits: tuple[bool, int | None, int | None, bool], inputs: set[Path], where: Where) -> int:
    tasks = frame_tasks(p, file, options, limits, inputs)
    summary = run_tasks(tasks, where, f"render {p.scene.name}", quiet=True)
    if summary is None or summary.failed:
        return Exit.INPUT_ERROR
    return Exit.OK
