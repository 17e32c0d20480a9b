"""`marionette solve takes/*.mtake --tracker T FILE -o solved/`: one task per take, each written as
`solved/<stem>.npz`, the take `marionette solve TAKE --tracker T FILE -o solved/<stem>.npz`
writes (the same arrays and metadata). What travels with a task is the take's path, FILE's and
the tracker's name; a worker compiles the tracker and its class and reads the take and the rig
from the shared path."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.farm.jobs.text import diagnostics_text
from marionette_lang.farm.tasks import Outcome, Task, TaskFailed

MARKER_FILES = (".c3d", ".trc")


@dataclass(frozen=True)
class SolveTake:
    take: str  # absolute
    file: str  # absolute: declares the tracker
    tracker: str
    species: str | None
    output: str  # absolute: named in the `wrote` line

    def __call__(self, staged: Path) -> Outcome:
        from marionette_lang.compiler import compile_path
        from marionette_lang.core.ir import RecordingError
        from marionette_lang.core.take import save_take
        from marionette_lang.tracking import RECORDINGS
        from marionette_lang.tracking.solving.pipeline import PipelineError, named_tracker, species_body

        diags = Diagnostics()
        program = compile_path(Path(self.file), diags, recordings=RECORDINGS, scenes=False)
        if program is None:
            raise TaskFailed(diagnostics_text(diags))
        take = Path(self.take)
        try:
            tracker, body = named_tracker(program, self.tracker)
            body = species_body(program, body, self.species)
        except PipelineError as exc:
            raise TaskFailed(f"{self.file}: error: {exc}") from None
        source = f"marionette solve {take.name} --tracker {tracker.name}"
        try:
            if take.suffix.lower() in MARKER_FILES:
                return self._markers(take, tracker, body, staged, source)
            from marionette_lang.tracking.solving.pipeline import process_take, solved_take

            out = process_take(take, tracker, body)
        except (PipelineError, RecordingError) as exc:
            raise TaskFailed(f"{take}: error: {exc}") from None
        save_take(staged, solved_take(out, tracker, body, source))
        return Outcome((*(f"{take}: warning: {w}" for w in out.warnings),
                        f"wrote {self.output}: {len(out.angles)} frames at {out.rate:g} Hz, {out.lost} lost frames "
                        f"filled, {out.seen:.0%} of group samples seen"))

    def _markers(self, take: Path, tracker, body, staged: Path, source: str) -> Outcome:  # type: ignore[no-untyped-def]
        from marionette_lang.core.take import Take, save_take
        from marionette_lang.tracking.solving.markers import solve_markers

        if not tracker.markers:
            raise TaskFailed(f"{self.file}: error: tracker `{tracker.name}` declares no markers, so it cannot read "
                             f"`{take.name}` (add `marker NAME on SEGMENT at X Y Z` lines)")
        out = solve_markers(take, tracker, body)
        fit = out.fit
        save_take(staged, Take("angles", out.rate, body.names, body.class_name, out.angles, out.root_at,
                               source=source, meta={"marker_rms_mm": f"{fit.rms * 1000:.2f}",
                                                    "marker_max_mm": f"{fit.max * 1000:.2f}"}))
        return Outcome((*(f"{take}: warning: {w}" for w in out.warnings),
                        f"wrote {self.output}: {len(out.angles)} frames at {out.rate:g} Hz, {len(tracker.markers)} "
                        f"markers, residual RMS {fit.rms * 1000:.1f} mm, max {fit.max * 1000:.1f} mm"))


def solve_tasks(takes: list[Path], outputs: list[Path], file: Path, tracker: str, species: str | None) -> list[Task]:
    tasks = []
    for take, out in zip(takes, outputs, strict=True):
        job = SolveTake(os.path.abspath(take), os.path.abspath(file), tracker, species, os.path.abspath(out))
        settings = json.dumps({"command": "solve", "take": job.take, "file": job.file, "tracker": tracker,
                               "species": species}, sort_keys=True)
        tasks.append(Task(str(take), Path(job.output), job, settings, (Path(job.take), Path(job.file))))
    return tasks
