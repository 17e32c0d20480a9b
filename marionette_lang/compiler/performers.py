"""Several performers on one stream (issue 16): the figures of a scene that take one recording through
different trackers are garments told apart by their LED ids, so no id may belong to two of them.

A scene's takes of a recording are checked as they are read: the second garment whose ids meet
an earlier one's on the same file is E171, located at its `via` with a note at the other's.
The same recording through the same tracker on two figures is one performer played twice, and
allowed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from marionette_lang.core.diagnostics import Diagnostic, Diagnostics, Span
from marionette_lang.core.ir import Tracker


def _ranges(ids: frozenset[int]) -> str:
    """`0..59, 64` for a set of ids: runs written as ranges."""
    out, run = [], []
    for i in sorted(ids):
        if run and i != run[-1] + 1:
            out.append(run)
            run = []
        run.append(i)
    out += [run] if run else []
    return ", ".join(f"{r[0]}..{r[-1]}" if len(r) > 1 else str(r[0]) for r in out)


@dataclass
class Performers:
    """The garments each recording is taken through in the scene being compiled."""

    diags: Diagnostics
    worn: dict[Path, list[tuple[Tracker, str, Span]]] = field(default_factory=dict)

    def scene(self) -> None:
        """A new scene: its streams are its own."""
        self.worn.clear()

    def wear(self, recording: Path, tracker: Tracker, figure: str, where: Span) -> bool:
        """Whether figure `figure` may take `recording` through `tracker`; E171 when its ids meet
        another garment's on the same stream."""
        key = recording.resolve()
        for other, who, at in self.worn.get(key, []):
            shared = tracker.led_ids & other.led_ids
            if other.name == tracker.name or not shared:
                continue
            self.diags.add(Diagnostic(
                "error", "E171", f"trackers `{other.name}` and `{tracker.name}` share LED ids {_ranges(shared)} "
                f"on `{recording.name}`, so figures `{who}` and `{figure}` cannot be told apart", where,
                f"give each performer's garment its own block: `ids A..B` in each tracker, with its `led` lines "
                f"inside it (tracker `{tracker.name}` claims {_ranges(tracker.led_ids)}, `{other.name}` "
                f"{_ranges(other.led_ids)})", ((at, f"figure `{who}` takes it via `{other.name}` here"),)))
            return False
        self.worn.setdefault(key, []).append((tracker, figure, where))
        return True
