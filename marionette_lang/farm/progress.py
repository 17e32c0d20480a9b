"""What a farm run shows on stderr: one progress bar over all its tasks (a terminal only, as
render's), each failure once with its task named as it happens, each lost worker once, and one
summary at the end: done, skipped, failed with each diagnostic."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from marionette_lang.farm.tasks import Result


@dataclass
class Summary:
    done: list[Result] = field(default_factory=list)  # committed by this run (or completed: `committed`)
    skipped: list[str] = field(default_factory=list)  # fresh in the manifest: not run
    failed: list[Result] = field(default_factory=list)

    def lines(self, what: str) -> list[str]:
        head = f"{what}: {len(self.done)} done, {len(self.skipped)} skipped, {len(self.failed)} failed"
        out = [head]
        for result in self.failed:
            out.append(f"failed: {result.name}:")
            out += [f"  {line}" for line in (result.error or "").rstrip().splitlines()]
        return out


class Progress:
    def __init__(self, total: int, what: str) -> None:
        from tqdm import tqdm

        self._bar = tqdm(total=total, unit="task", desc=what, file=sys.stderr, disable=None, leave=False,
                         dynamic_ncols=True)
        self._told: set[tuple[str, str]] = set()

    def say(self, line: str) -> None:
        self._bar.write(line, file=sys.stderr)

    def finished(self, result: Result, quiet: bool) -> None:
        """A task's end: its notes unless `quiet` (a batch of many says only its summary), its
        failure once, and a step of the bar."""
        if result.status == "failed":
            first = (result.error or "").strip().splitlines()[:1]
            self.say(f"{result.name}: failed on {result.worker}: {first[0] if first else '(no message)'}")
        elif not quiet:
            for note in result.notes:
                self.say(note)
        self._bar.update(1)

    def lost(self, worker: str, running: list[str]) -> None:
        """A worker that left while running tasks, once each (the scheduler reruns them elsewhere)."""
        key = (worker, ",".join(sorted(running)))
        if key in self._told:
            return
        self._told.add(key)
        what = ", ".join(sorted(running)) if running else "no task"
        self.say(f"worker {worker} was lost while running {what}; rescheduled on another worker")

    def close(self) -> None:
        self._bar.close()
