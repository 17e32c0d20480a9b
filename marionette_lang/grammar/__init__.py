"""The lark LALR parser for `.mar` files and its syntax diagnostics.

Comments live inside the separator token (a comment always ends a line), so they are
collected by a lexer callback and handed to the formatter with their positions.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from marionette_lang.compiler.diagnostics import Diagnostics, Span

GRAMMAR = Path(__file__).with_name("marionette.lark")
_COMMENT = re.compile(r"#[^\n]*")

FRIENDLY = {
    "NAME": "a name", "NUMBER": "a number", "STRING": "a string", "AXIS": "an axis (x, y or z)",
    "GLOBE_KEY": "lon, lat or radius", "_SEP": "end of line", "LBRACE": "`{`", "RBRACE": "`}`",
    "COLON": "`:`", "DOT": "`.`", "MORETHAN": "`>`", "$END": "end of file", "__ANON_0": "`..`",
}


@dataclass(frozen=True)
class Comment:
    text: str
    line: int
    col: int


@dataclass(frozen=True)
class ParsedFile:
    path: str
    text: str
    tree: Tree
    comments: tuple[Comment, ...]


_sink: list[list[Comment]] = []  # the comment list of the parse in progress, if any


def _on_sep(tok: Token) -> Token:
    if _sink and "#" in tok:
        line, col = tok.line or 1, tok.column or 1
        for m in _COMMENT.finditer(tok):
            before = tok[: m.start()]
            nl = before.count("\n")
            c = col + m.start() if nl == 0 else m.start() - before.rfind("\n")
            _sink[-1].append(Comment(m.group(), line + nl, c))
    return tok


def _on_comment(tok: Token) -> Token:
    if _sink:
        _sink[-1].append(Comment(str(tok), tok.line or 1, tok.column or 1))
    return tok


@lru_cache(maxsize=1)
def parser() -> Lark:
    return Lark(GRAMMAR.read_text(encoding="utf-8"), parser="lalr", propagate_positions=True,
                maybe_placeholders=False, lexer_callbacks={"_SEP": _on_sep, "COMMENT": _on_comment})


def bare_parse(text: str) -> Tree:
    """Plain lark parsing with no diagnostics work: the benchmark's baseline."""
    return parser().parse(text)


def parse(text: str, path: str, diags: Diagnostics) -> ParsedFile | None:
    """Parse one file; on a syntax error report it and return None.

    Only the first syntax error is reported: LALR recovery by skipping tokens mostly
    produces follow-on errors that are not the user's. Semantic errors, which are
    independent of each other, are all reported by the later stages.
    """
    comments: list[Comment] = []
    _sink.append(comments)
    try:
        tree = parser().parse(text)
    except UnexpectedInput as exc:
        _report(exc, text, path, diags)
        return None
    finally:
        _sink.pop()
    return ParsedFile(path, text, tree, tuple(comments))


def _report(exc: UnexpectedInput, text: str, path: str, diags: Diagnostics) -> None:
    line = max(1, getattr(exc, "line", 1) or 1)
    col = max(1, getattr(exc, "column", 1) or 1)
    if isinstance(exc, UnexpectedCharacters):
        ch = text[exc.pos_in_stream] if 0 <= exc.pos_in_stream < len(text) else "?"
        hint = None
        if ch.isupper():
            hint = "names are lowercase identifiers ([a-z_][a-z0-9_]*)"
        elif ch == '"':
            hint = "a string ends on the line it starts"
        diags.error("E001", f"unexpected character `{ch}`", Span(path, line, col, line, col + 1), hint)
        return
    if isinstance(exc, UnexpectedEOF) or (isinstance(exc, UnexpectedToken) and exc.token.type == "$END"):
        last = text.rstrip().splitlines() or [""]
        span = Span(path, len(last), max(1, len(last[-1])), len(last), len(last[-1]) + 1)
        diags.error("E001", "unexpected end of file", span, "is a closing `}` missing?")
        return
    assert isinstance(exc, UnexpectedToken)
    tok = exc.token
    shown = "end of line" if tok.type == "_SEP" else f"`{tok}`"
    expected = sorted({FRIENDLY.get(t, _literal(t)) for t in exc.expected})
    hint = "expected " + ", ".join(expected[:8]) if expected else None
    end = col + (1 if tok.type == "_SEP" else len(str(tok)))
    diags.error("E001", f"unexpected {shown}", Span(path, line, col, line, end), hint)


def _literal(terminal: str) -> str:
    """Lark names keyword terminals after their text (`CLASS` for "class")."""
    return f"`{terminal.lower()}`" if terminal.isalpha() else terminal
