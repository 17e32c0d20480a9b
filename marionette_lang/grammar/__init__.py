"""The lark LALR parser for `.mar` files and its syntax diagnostics.

Comments live inside the separator token (a comment always ends a line); `comments`
finds them after a successful parse, with their positions, for the formatter.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken
from lark.grammar import Rule
from lark.tree import Meta

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.names import did_you_mean
from marionette_lang.grammar.drive import Driver, Unsupported

GRAMMAR = Path(__file__).with_name("marionette.lark")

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


class _Tree(Tree):
    """A parse tree node that knows the first and last tokens it spans (None for an empty
    node) and makes lark's `Meta` from them when first asked: attributes rather than a
    `Meta` or a tuple per node keep the parse's garbage-collector load at lark's own."""

    def __init__(self, data: str, children: list, meta: Meta | None = None, first: Token | None = None,
                 last: Token | None = None) -> None:
        self.data = data
        self.children = children
        self._meta = meta
        self._first = first
        self._last = last

    @property
    def meta(self) -> Meta:
        m = self._meta
        if m is None:
            m = self._meta = Meta()
            first, last = self._first, self._last
            if first is not None and last is not None:
                m.empty = False
                m.line, m.column, m.start_pos = first.line, first.column, first.start_pos
                m.end_line, m.end_column, m.end_pos = last.end_line, last.end_column, last.end_pos
        return m


def _ends(children: list) -> tuple[Token | None, Token | None]:
    """The first and last tokens of a node whose matched children are `children`, as lark's
    `propagate_positions=True` finds them: keywords and separators included, empty nodes
    skipped; (None, None) when there are none."""
    for c in children:
        if isinstance(c, Token):
            first = c
            break
        first = c._first
        if first is not None:
            break
    else:
        return None, None
    c = children[-1]
    if isinstance(c, Token):
        return first, c
    if c._last is not None:
        return first, c._last
    for c in reversed(children):
        if isinstance(c, Token):
            return first, c
        if c._last is not None:
            return first, c._last
    return None, None  # unreachable: the first loop found a positioned child


def _tree_builder(rule: Rule) -> Callable[[list], Tree]:
    """The reduce callback for `rule`: lark's child filtering and tree building in one step,
    plus positions.

    It builds the tree lark builds with `maybe_placeholders=False` (keywords and `_`
    terminals dropped, `_rule` children inlined), with the positions of
    `propagate_positions=True`, at a fraction of that option's cost (it was most of the
    front end's budget over a bare parse: bench row c checks both against lark's own).
    `data` is a plain `str` rather than lark's `Token`, whose `==` runs in Python, so the
    compiler's many `tree.data == "..."` tests stay cheap.
    """
    name = str(rule.origin.name)
    keep_all = rule.options.keep_all_tokens
    include = [(i, not sym.is_term and sym.name.startswith("_")) for i, sym in enumerate(rule.expansion)
               if keep_all or not (sym.is_term and sym.filter_out)]
    if not rule.expansion:
        def build_empty(children: list) -> Tree:
            return _Tree(name, children)

        return build_empty

    # The first and last children nearly always carry the node's ends; `_ends` scans past
    # empty nodes when they do not.
    if len(include) == len(rule.expansion) and not any(expand for _, expand in include):
        def build_all(children: list) -> Tree:
            c = children[0]
            first = c if isinstance(c, Token) else c._first
            c = children[-1]
            last = c if isinstance(c, Token) else c._last
            if first is None or last is None:
                first, last = _ends(children)
            return _Tree(name, children, None, first, last)

        return build_all

    def build(children: list) -> Tree:
        c = children[0]
        first = c if isinstance(c, Token) else c._first
        c = children[-1]
        last = c if isinstance(c, Token) else c._last
        if first is None or last is None:
            first, last = _ends(children)
        kept: list = []
        for i, expand in include:
            if not expand:
                kept.append(children[i])
            elif kept:
                kept += children[i].children
            else:  # lark's trick for left recursion: grow the inlined child's list in place
                kept = children[i].children
        return _Tree(name, kept, None, first, last)

    return build


class _UnsupportedGrammar(Exception):
    """The grammar uses a lark feature `_tree_builder` does not reproduce."""


class _PositionedLark(Lark):
    """A LALR parser building its trees with `_tree_builder`."""

    def _prepare_callbacks(self) -> None:
        super()._prepare_callbacks()
        rules = [key for key in self._callbacks if isinstance(key, Rule)]
        if any(r.alias or r.options.expand1 or r.options.template_source for r in rules):
            raise _UnsupportedGrammar("_tree_builder handles neither aliases, `?rule`s nor templates")
        for rule in rules:
            self._callbacks[rule] = _tree_builder(rule)


_PROBE = "class c {\n  segment s parent root length 1cm\n}\n"


@lru_cache(maxsize=1)
def parser() -> Lark:
    """The parser, built once. `_PositionedLark` leans on lark internals (`_prepare_callbacks`,
    `_callbacks`); should a lark release change them, a probe parse notices and the plain
    `reference_parser` (slower, same trees) is used instead."""
    try:
        fast = _PositionedLark(GRAMMAR.read_text(encoding="utf-8"), parser="lalr", maybe_placeholders=False)
        probe = fast.parse(_PROBE)
        if isinstance(probe, _Tree) and probe.children[0].meta.end_line == 3:
            return fast
    except (AttributeError, TypeError, _UnsupportedGrammar):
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
