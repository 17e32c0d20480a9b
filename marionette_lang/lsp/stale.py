"""Lines of the last version of a buffer that parsed, matched to the lines of the current one.

While the buffer has a syntax error there is no tree to answer hover or go-to-definition from, but
most of it is as it was: on every line left unchanged since the last version that parsed, the
server answers from that version's tree, and moves what it finds back to where it is now.
"""

from __future__ import annotations

from dataclasses import replace
from difflib import SequenceMatcher

from marionette_lang.core.diagnostics import Span

# difflib's matcher is quadratic (and worse on repeated lines): past this many line pairs in the
# part between the common head and tail, that part's lines get no stale answer.
MAX_DIFF_PAIRS = 250_000


class LineMap:
    """1-based line numbers between an old text's lines and a new one's, for lines in blocks the two
    share exactly; None for a line that was added, removed or changed.

    The lines both texts start and end with are matched first, in linear time; only the part
    between (usually the lines being edited) goes to difflib, and only if it is small enough."""

    def __init__(self, old: list[str], new: list[str]) -> None:
        self._to_old: dict[int, int] = {}
        self._to_new: dict[int, int] = {}
        head = 0
        while head < min(len(old), len(new)) and old[head] == new[head]:
            head += 1
        tail = 0
        while tail < min(len(old), len(new)) - head and old[-1 - tail] == new[-1 - tail]:
            tail += 1
        self._match(0, 0, head)
        self._match(len(old) - tail, len(new) - tail, tail)
        middle_old, middle_new = old[head:len(old) - tail], new[head:len(new) - tail]
        if len(middle_old) * len(middle_new) <= MAX_DIFF_PAIRS:
            for block in SequenceMatcher(None, middle_old, middle_new, autojunk=False).get_matching_blocks():
                self._match(head + block.a, head + block.b, block.size)

    def _match(self, a: int, b: int, size: int) -> None:
        """Lines a.. of the old text are lines b.. of the new one, for `size` lines (0-based)."""
        for k in range(size):
            self._to_old[b + k + 1] = a + k + 1
            self._to_new[a + k + 1] = b + k + 1

    def to_old(self, line: int) -> int | None:
        return self._to_old.get(line)

    def to_new(self, line: int) -> int | None:
        return self._to_new.get(line)

    def moved(self, span: Span) -> Span | None:
        """An old span where it is in the new text; None if either of its lines changed."""
        start, end = self.to_new(span.line), self.to_new(span.end_line)
        return None if start is None or end is None else replace(span, line=start, end_line=end)
