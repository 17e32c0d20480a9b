"""Lines of the last version of a buffer that parsed, matched to the lines of the current one.

While the buffer has a syntax error there is no tree to answer hover or go-to-definition from, but
most of it is as it was: on every line left unchanged since the last version that parsed, the
server answers from that version's tree, and moves what it finds back to where it is now.
"""

from __future__ import annotations

from dataclasses import replace
from difflib import SequenceMatcher

from marionette_lang.core.diagnostics import Span


class LineMap:
    """1-based line numbers between an old text's lines and a new one's, for lines in blocks the two
    share exactly; None for a line that was added, removed or changed."""

    def __init__(self, old: list[str], new: list[str]) -> None:
        self._to_old: dict[int, int] = {}
        self._to_new: dict[int, int] = {}
        for block in SequenceMatcher(None, old, new, autojunk=False).get_matching_blocks():
            for k in range(block.size):
                self._to_old[block.b + k + 1] = block.a + k + 1
                self._to_new[block.a + k + 1] = block.b + k + 1

    def to_old(self, line: int) -> int | None:
        return self._to_old.get(line)

    def to_new(self, line: int) -> int | None:
        return self._to_new.get(line)

    def moved(self, span: Span) -> Span | None:
        """An old span where it is in the new text; None if either of its lines changed."""
        start, end = self.to_new(span.line), self.to_new(span.end_line)
        return None if start is None or end is None else replace(span, line=start, end_line=end)
