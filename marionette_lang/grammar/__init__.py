"""The lark LALR parser for `.mar` files and its syntax diagnostics.

Comments live inside the separator token (a comment always ends a line); `comments`
finds them after a successful parse, with their positions, for the formatter.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from functools import lru_cache

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.names import did_you_mean
from marionette_lang.grammar import tables
from marionette_lang.grammar.drive import Driver, Unsupported
from marionette_lang.grammar.tables import GRAMMAR
from marionette_lang.grammar.trees import PositionedLark, PositionedTree, UnsupportedGrammar

FRIENDLY = {
    "NAME": "a name", "NUMBER": "a number", "STRING": "a string", "AXIS": "an axis (x, y or z)",
    "GLOBE_KEY": "lon, lat or radius", "_SEP": "end of line", "LBRACE": "`{`", "RBRACE": "`}`",
    "COLON": "`:`", "QNAME": "a qualified name (`module.name`)",
    "DOT": "`.`", "MORETHAN": "`>`", "$END": "end of file", "__ANON_0": "`..`",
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


_STRING_OR_COMMENT = re.compile(r'"[^"\n]*"|#[^\n]*')


def comments(text: str) -> tuple[Comment, ...]:
    """The comments of a text that parsed, with their 1-based line and column.

    In text the grammar accepts, a `#` outside a string always starts a comment that
    runs to the end of the line, so a scan for strings and comments finds exactly the
    comments the lexer skipped (inside `_SEP` or as `COMMENT`), without a lexer callback
    on every line's separator.
    """
    out: list[Comment] = []
    line, line_start, pos = 1, 0, 0
    for m in _STRING_OR_COMMENT.finditer(text):
        if text[m.start()] != "#":
            continue
        start = m.start()
        newlines = text.count("\n", pos, start)
        if newlines:
            line += newlines
            line_start = text.rfind("\n", pos, start) + 1
        pos = start
        out.append(Comment(m.group(), line, start - line_start + 1))
    return tuple(out)


_PROBE = "class c {\n  segment s parent root length 1cm\n}\n"


@lru_cache(maxsize=1)
def parser() -> Lark:
    """The parser, made once: from the stored tables where they match the grammar (grammar/tables.py),
    else built from it. `PositionedLark` leans on lark internals (`_prepare_callbacks`,
    `_callbacks`); should a lark release change them, a probe parse notices and the plain
    `reference_parser` (slower, same trees) is used instead."""
    try:
        text = GRAMMAR.read_text(encoding="utf-8")
        fast = tables.load(text) or PositionedLark(text, **tables.OPTIONS)
        probe = fast.parse(_PROBE)
        if isinstance(probe, PositionedTree) and probe.children[0].meta.end_line == 3:
            return fast
    except (AttributeError, TypeError, UnsupportedGrammar):
        pass  # lark's internals changed: fall back to the plain parser below
    return reference_parser()


def reference_parser() -> Lark:
    """The same grammar built the plain way, with lark's own `propagate_positions=True`:
    `parser()` must give equal trees with equal positions (checked by bench row c)."""
    return Lark(GRAMMAR.read_text(encoding="utf-8"), parser="lalr", propagate_positions=True,
                maybe_placeholders=False)


@lru_cache(maxsize=1)
def driver() -> Driver | None:
    """`parser()`'s tables run as one loop (grammar/drive.py), or None should this lark
    release hold them where `Driver` does not look (a probe parse must agree with lark's)."""
    if os.environ.get("MARIONETTE_PARSER") == "lark":  # lark's own loop: bench row 13c's baseline, an escape hatch
        return None
    lark = parser()
    try:
        fast = Driver(lark)
        probe = fast.parse(_PROBE)
    except (AttributeError, TypeError, KeyError, Unsupported):
        return None
    return fast if probe is not None and probe == lark.parse(_PROBE) else None


def tree_and_tokens(text: str, keep: list[Token] | None = None, states: list[int] | None = None) -> Tree:
    """The parse tree of `text` (lark's exceptions propagate), and with `keep` every token the
    parser was fed (and with `states` the driver's state for each). The driver runs first; lark
    itself parses only what the driver refused, to raise the error the diagnostics are made from."""
    fast = driver()
    if fast is not None:
        start = len(keep) if keep is not None else 0
        tree = fast.parse(text, keep, states)
        if tree is not None:
            return tree
        if keep is not None:
            del keep[start:]
        if states is not None:
            states.clear()
    if keep is None:
        return parser().parse(text)
    interactive = parser().parse_interactive(text)
    keep.extend(interactive.iter_parse())
    return interactive.feed_eof()


@lru_cache(maxsize=1)
def kept_types() -> frozenset[str]:
    """The token types the parse tree keeps (names, numbers, strings, ...); the others, keywords,
    punctuation and separators, are dropped. By type, as no terminal is kept in one rule and
    dropped in another (then this would be wrong, so it is checked)."""
    kept: set[str] = set()
    dropped: set[str] = set()
    for rule in parser().rules:
        for sym in rule.expansion:
            if sym.is_term:
                (kept if rule.options.keep_all_tokens or not sym.filter_out else dropped).add(sym.name)
    if kept & dropped:
        raise Unsupported(f"terminals both kept and dropped: {sorted(kept & dropped)}")
    return frozenset(kept)


def bare_parse(text: str) -> Tree:
    """The project's parser with no diagnostics or comment work (bench row c's baseline is
    plainer still: `lark.Lark(grammar, parser="lalr")`, no positions)."""
    return tree_and_tokens(text)


def parse(text: str, path: str, diags: Diagnostics) -> ParsedFile | None:
    """Parse one file; on a syntax error report it and return None.

    Only the first syntax error is reported: LALR recovery by skipping tokens mostly
    produces follow-on errors that are not the user's. Semantic errors, which are
    independent of each other, are all reported by the later stages.
    """
    try:
        tree = tree_and_tokens(text)
    except UnexpectedInput as exc:
        _report(exc, text, path, diags)
        return None
    return ParsedFile(path, text, tree, comments(text))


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
        shown = f"`{ch}`" if ch.isprintable() else f"U+{ord(ch):04X}"  # a NUL or no-break space is invisible
        diags.error("E001", f"unexpected character {shown}", Span(path, line, col, line, col + 1), hint)
        return
    if isinstance(exc, UnexpectedEOF) or (isinstance(exc, UnexpectedToken) and exc.token.type == "$END"):
        last = text.rstrip().split("\n")  # lines as the lexer counts them (not str.splitlines)
        span = Span(path, len(last), max(1, len(last[-1])), len(last), len(last[-1]) + 1)
        diags.error("E001", "unexpected end of file", span, "is a closing `}` missing?")
        return
    assert isinstance(exc, UnexpectedToken)
    tok = exc.token
    shown = "end of line" if tok.type == "_SEP" else f"`{tok}`"
    try:  # what can really come next: LALR's merged states make `exc.expected` a wider set
        acceptable = exc.interactive_parser.accepts() or set(exc.expected)
    except Exception:
        acceptable = set(exc.expected)
    expected = sorted({FRIENDLY.get(t, _literal(t)) for t in acceptable})
    keywords = [t.lower() for t in acceptable if t.isalpha() and t.isupper() and t not in FRIENDLY]
    close = did_you_mean(str(tok), keywords) if tok.type == "NAME" else None
    hint = close or ("expected " + ", ".join(expected[:12]) if expected else None)
    end = col + (1 if tok.type == "_SEP" else len(str(tok)))
    diags.error("E001", f"unexpected {shown}", Span(path, line, col, line, end), hint)


def _literal(terminal: str) -> str:
    """Lark names keyword terminals after their text (`CLASS` for "class")."""
    return f"`{terminal.lower()}`" if terminal.isalpha() else terminal
