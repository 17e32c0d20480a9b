"""Diagnostics: located errors and warnings, collected for a whole run.

Every stage appends to one `Diagnostics` bag instead of raising, so a run reports
all of a file's errors at once (SPEC section 7).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TextIO


@dataclass(frozen=True, order=True, init=False)
class Span:
    """A source range: 1-based line and column of the first and past-the-last character."""

    path: str
    line: int
    col: int
    end_line: int
    end_col: int

    def __init__(self, path: str, line: int, col: int, end_line: int, end_col: int) -> None:
        # Stored straight into the instance's dict instead of the frozen dataclass's five
        # `object.__setattr__` calls (and a third faster than one `update` with keywords): a
        # large file makes a span for every item it declares (400,000 for 100,000 segments).
        d = self.__dict__
        d["path"] = path
        d["line"] = line
        d["col"] = col
        d["end_line"] = end_line
        d["end_col"] = end_col


@dataclass(frozen=True)
class Diagnostic:
    severity: str  # "error" or "warning"
    code: str
    message: str  # its first line is the header's; any further lines are details (see `render`)
    span: Span | None = None
    hint: str | None = None
    # Notes at other places the diagnostic is about (a hidden source's hider), each a span and a line
    # of text: shown after the carets with their own source line, and as LSP related information.
    related: tuple[tuple[Span, str], ...] = ()


@dataclass
class Diagnostics:
    """The bag every stage writes into; `sources` maps a path to its text for carets."""

    items: list[Diagnostic] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    # What `items` holds, for `add`'s repeat check without a list scan. Change `items` only through
    # `add` and `keep`, which keep this in step (it is made from `items` once, if they were given).
    _seen: set[Diagnostic] = field(default_factory=set, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._seen = set(self.items)

    def error(self, code: str, message: str, span: Span | None = None, hint: str | None = None) -> None:
        self.add(Diagnostic("error", code, message, span, hint))

    def warning(self, code: str, message: str, span: Span | None = None, hint: str | None = None,
                related: tuple[tuple[Span, str], ...] = ()) -> None:
        self.add(Diagnostic("warning", code, message, span, hint, related))

    def add(self, diag: Diagnostic) -> None:
        if diag not in self._seen:  # a shared file seen twice must not repeat itself
            self._seen.add(diag)
            self.items.append(diag)

    def keep(self, wanted: Callable[[Diagnostic], bool], start: int = 0) -> None:
        """Drop the diagnostics from `start` on that are not `wanted` (follow-on noise), in place."""
        self.items[start:] = [d for d in self.items[start:] if wanted(d)]
        self._seen = set(self.items)

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.items if d.severity == "error"]

    @property
    def has_errors(self) -> bool:
        return any(d.severity == "error" for d in self.items)

    def render(self, diag: Diagnostic) -> str:
        return render(diag, self.sources)

    def print(self, stream: TextIO | None = None) -> None:
        stream = stream or sys.stderr
        for diag in self.items:  # a terminal gets long lines as a window around the caret
            print(render(diag, self.sources, shown=SHOWN), file=stream)


@lru_cache(maxsize=8)
def _lines(text: str) -> tuple[str, ...]:
    """A text's lines, split once per text rather than once per diagnostic (N errors in one file
    would cost N x its size). Lines end at "\n" only, as the lexer counts them; str.splitlines
    would also break at \f, \v, U+2028 and others, which may sit in comments and strings."""
    return tuple(ln.removesuffix("\r") for ln in text.split("\n"))


SHOWN = 240  # printed to a terminal, a longer source line is shown as this much of it around the caret


def _window(src: str, col: int, width: int, size: int) -> tuple[str, int, int]:
    """A line of at most `size` characters is shown whole; a longer one (a 1 MB line with an error
    on each statement would print it once an error) as `size` of them from a little before the
    span, with `...` where it was cut. Returns the text, the caret's column and its width."""
    if len(src) <= size:
        return src, col, width
    start = max(0, min(col - 1 - size // 4, len(src) - size))
    end = start + size
    shown = ("..." if start else "") + src[start:end] + ("..." if end < len(src) else "")
    at = col - start + (3 if start else 0)
    return shown, at, max(1, min(width, end - (col - 1)))


def render(diag: Diagnostic, sources: dict[str, str], shown: int | None = None) -> str:
    """`path:line:col: error[E123]: message`, the source line, a caret run, a hint.

    The source line is shown whole, or with `shown` as a window of that many characters around
    the caret (what `Diagnostics.print` does: the terminal's view, where a 1 MB line with an error
    on each statement would otherwise print a megabyte per error).

    A message of several lines keeps the header short: its first line is the header's, and each
    further line (one detail, such as a definition and its include chain) follows the carets,
    indented like the hint."""
    first, *details = diag.message.split("\n")
    head = f"{diag.severity}[{diag.code}]: {first}"
    lines: list[str] = []
    span = diag.span
    if span is None:
        lines.append(head)
    else:
        lines.append(f"{span.path}:{span.line}:{span.col}: {head}")
        lines += _carets(span, sources, shown)
    lines.extend(f"  {detail}" for detail in details)
    for where, note in diag.related:  # each note at its own place: `  note: path:line:col: text`, its carets
        lines.append(f"  note: {where.path}:{where.line}:{where.col}: {note}")
        lines += _carets(where, sources, shown)
    if diag.hint:
        lines.append(f"  hint: {diag.hint}")
    return "\n".join(lines)


def _carets(span: Span, sources: dict[str, str], shown: int | None) -> list[str]:
    """The span's source line (or `shown` characters of it around the caret) and a caret run."""
    text = sources.get(span.path)
    if text is None:
        return []
    src_lines = _lines(text)
    if not 1 <= span.line <= len(src_lines):
        return []
    src = src_lines[span.line - 1]  # expandtabs(1) maps a tab to one space: columns stay
    width = span.end_col - span.col if span.end_line == span.line else len(src) - span.col + 1
    col = span.col
    if shown is not None:
        src, col, width = _window(src, col, width, shown)
    src = src.expandtabs(1)
    gutter = f"{span.line:>4} | "
    return [gutter + src, " " * (len(gutter) + col - 1) + "^" * max(1, width)]
