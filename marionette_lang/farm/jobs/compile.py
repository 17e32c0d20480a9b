"""`marionette compile scenes/*.mar -o out/`: one task per source file, each written as
`out/<stem>.usda` (or the suffix of `--format`), what `marionette compile FILE -o out/<stem>.usda`
writes, byte for byte. What travels with a task is the source's path and the options; a worker
reads the source, everything it `use`s and the takes it plays from the shared path."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.farm.jobs.text import diagnostics_text, warnings_of
from marionette_lang.farm.tasks import Outcome, Task, TaskFailed


@dataclass(frozen=True)
class CompileScene:
    file: str  # absolute
    output: str  # absolute: named in the `wrote` line
    scene: str | None
    clamp: bool
    bake: bool
    memory_budget: int | None
    max_points: int | None
    allow_outside_root: bool

    def __call__(self, staged: Path) -> Outcome:
        from marionette_lang.compiler import budget, load_program
        from marionette_lang.core.outputs import free_bytes
        from marionette_lang.tracking import RECORDINGS
        from marionette_lang.usd.geometry import bake_fits
        from marionette_lang.usd.writer import write_scene

        diags = Diagnostics()
        loaded = load_program(Path(self.file), diags, scene=self.scene, clamp=self.clamp,
                              memory_budget=self.memory_budget, max_points=self.max_points,
                              allow_outside_root=self.allow_outside_root, recordings=RECORDINGS)
        scene = None if loaded is None else loaded[1]
        if scene is not None and self.bake and not bake_fits(scene, self.memory_budget, diags):
            scene = None
        if scene is not None:
            need = budget.output_bytes(scene, text=staged.suffix.lower() == ".usda", bake=self.bake)
            free = free_bytes(staged)
            if free is not None and need > free:
                diags.error("E075", f"cannot write `{self.output}`: scene `{scene.name}` needs up to "
                            f"{budget.size(need)} there, and its disk has {budget.size(free)} free", scene.span,
                            "free some space, write to another disk, or write .usdc")
                scene = None
        if scene is None:
            raise TaskFailed(diagnostics_text(diags))
        try:
            write_scene(scene, staged, bake=self.bake)
        except OSError as exc:
            raise TaskFailed(f"error[E061]: cannot write `{self.output}`: {exc.strerror or exc}") from None
        frames, figures = scene.frame_count, len(scene.figures)
        wrote = (f"wrote {self.output} (scene {scene.name}: {frames} frame{'s' * (frames != 1)}, "
                 f"{figures} figure{'s' * (figures != 1)})")
        return Outcome((*warnings_of(diags), wrote))


def compile_tasks(files: list[Path], outputs: list[Path], scene: str | None, clamp: bool, bake: bool,
                  limits: tuple[int | None, int | None, bool]) -> list[Task]:
    """A task per source file and its output. `limits`: memory budget, max points, allow outside root."""
    budget, points, outside = limits
    tasks = []
    for file, out in zip(files, outputs, strict=True):
        job = CompileScene(os.path.abspath(file), os.path.abspath(out), scene, clamp, bake, budget, points, outside)
        settings = json.dumps({"command": "compile", "file": job.file, "scene": scene, "clamp": clamp, "bake": bake,
                               "memory_budget": budget, "max_points": points, "allow_outside_root": outside},
                              sort_keys=True)
        tasks.append(Task(str(file), Path(job.output), job, settings, (Path(job.file),)))
    return tasks
