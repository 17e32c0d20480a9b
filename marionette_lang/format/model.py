"""The formatter's view of a parsed file: every token, the parse tree laid over them, the comments.

The parse tree drops keywords, punctuation and separators, so layout cannot work from the tree
alone; the token stream alone cannot tell where `walk { step 70cm speed 1.3m/s }` splits its
options. Each `Node` therefore lists its parts in source order: child nodes and the indices of
the tokens it owns directly, keywords included. Separators (`_SEP`: newlines, `;`, comments) are
kept out of the token list; what layout needs of them is recorded as comments, blank lines and
which brace pairs held a line break.
"""

from __future__ import annotations

import re
from bisect import bisect_left, bisect_right
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from lark import Lark, Token, Tree

from marionette_lang.grammar import Comment, comments, kept_types, tree_and_tokens
from marionette_lang.grammar.trees import PositionedTree

SEP = "_SEP"
_PLAIN = object()
_WORD = re.compile(r"[a-z_][a-z0-9_]*")


class Node:
    """A tree node over token indices `first..last`; `parts` holds child nodes and owned tokens.

    `parts` is made when first asked for, from the parse tree: the layout of a statement with
    no braces reads its child nodes' `first..last` only, so most nodes of a large file (a
    segment's `parent` and `length`) never lay out their own parts."""

    __slots__ = ("_filler", "_parts", "_tree", "data", "first", "last")

    def __init__(self, data: str, first: int, last: int, parts: list[Node | int] | None = None,
                 tree: Tree | None = None, filler: _Filler | None = None) -> None:
        self.data, self.first, self.last = data, first, last
        self._parts, self._tree, self._filler = parts, tree, filler

    @property
    def parts(self) -> list[Node | int]:
        parts = self._parts
        if parts is None:
            assert self._filler is not None and self._tree is not None
            parts = self._parts = self._filler.parts(self, self._tree, Node)
            self._tree = None
        return parts

    def ranges(self) -> list[int | tuple[str, int, int]]:
        """`parts` with each child node as (data, first, last), made without the child nodes: what
        the layout of a statement with no braces reads (layout `_flat_cells`)."""
        if self._parts is not None:
            return [p if p.__class__ is int else (p.data, p.first, p.last) for p in self._parts]  # type: ignore[union-attr]
        assert self._filler is not None and self._tree is not None
        return self._filler.parts(self, self._tree, None)  # type: ignore[return-value]


@dataclass(frozen=True)
class Note:
    """An own-line comment, and whether a blank line came before it."""

    text: str
    blank: bool


@dataclass
class Source:
    tokens: list[Token]  # without separators
    named: set[int]  # tokens the tree keeps (names, numbers, strings); the rest are keywords and punctuation
    root: Node
    breaks: list[int]  # start offsets of separators, sorted: a brace pair around one held a line break
    trailing: dict[int, str] = field(default_factory=dict)  # token index -> the comment ending its line
    leading: dict[int, list[Note]] = field(default_factory=dict)  # token index -> own-line comments before it
    blank: set[int] = field(default_factory=set)  # tokens with a blank line before them
    texts: list[str] = field(init=False)  # each token's text, made once: layout asks for it often
    keywords: set[int] = field(init=False)  # keywords and operators such as `then`, `->`, `=`
    braces: list[int] = field(init=False)  # the indices of the `{` tokens, sorted

    def __post_init__(self) -> None:
        self.texts = texts = [t.value for t in self.tokens]  # a token's value is its text, a plain str
        named = self.named
        words: dict[str, bool] = {}  # a text's verdict, once: a large file repeats a few keywords
        for text in set(texts):
            words[text] = _WORD.fullmatch(text) is not None or text in ("->", "=")
        self.keywords = {i for i, text in enumerate(texts) if words[text] and i not in named}
        self.braces = [i for i, text in enumerate(texts) if text == "{" and i not in named]

    def has_brace(self, first: int, last: int) -> bool:
        """Whether a `{` is among the tokens first..last."""
        k = bisect_left(self.braces, first)
        return k < len(self.braces) and self.braces[k] <= last

    def text(self, i: int) -> str:
        return self.texts[i]

    def keyword(self, part: Node | int) -> bool:
        """A keyword or operator such as `then`, `->`, `=` (not a name the tree keeps)."""
        return part.__class__ is int and part in self.keywords

    def punct(self, part: Node | int, text: str) -> bool:
        return part.__class__ is int and self.texts[part] == text and part not in self.named  # type: ignore[index]

    def broken(self, open_: int, close: int) -> bool:
        """Whether a separator (newline, `;` or comment) lay between two tokens."""
        lo, hi = self.tokens[open_].end_pos, self.tokens[close].start_pos
        return bisect_left(self.breaks, hi) > bisect_left(self.breaks, lo)


def tokens_and_tree(lark: Lark | None, text: str, states: list[int] | None = None) -> tuple[list[Token], Tree]:
    """Parse `text`, keeping every token the lexer produced (lark's exceptions propagate):
    with the project's parser (its fast driver) when `lark` is None, else with `lark`. `states`
    gets the state each token was lexed in when the driver parsed it (else stays empty)."""
    if lark is not None:
        interactive = lark.parse_interactive(text)
        toks = list(interactive.iter_parse())
        return toks, interactive.feed_eof()
    kept: list[Token] = []
    tree = tree_and_tokens(text, kept, states)
    return kept, tree


def build(text: str, toks: list[Token], tree: Tree) -> Source:
    kept = [t for t in toks if t.type != SEP]
    starts = [t.start_pos for t in kept]
    index = dict(zip(starts, range(len(starts)), strict=True))
    kinds = kept_types() if hasattr(tree, "_first") else None  # the project's grammar: known by type
    named = set() if kinds is None else {i for i, t in enumerate(kept) if t.type in kinds}
    filler = _Filler(index, starts, named if kinds is None else None)
    root = Node(str(tree.data), 0, len(kept) - 1, None, tree, filler)
    if kinds is None:  # another grammar: walk the whole tree now, so `named` is complete
        stack = [root]
        while stack:
            stack.extend(p for p in stack.pop().parts if p.__class__ is Node)
    src = Source(kept, named, root, [t.start_pos for t in toks if t.type == SEP])
    _place_comments(src, text)
    return src


class _Filler:
    """Makes a node's parts: its tree's children, and the tokens between them that it owns.
    With `named`, it also records the tokens the tree keeps as it meets them."""

    def __init__(self, index: dict[int, int], starts: list[int], named: set[int] | None) -> None:
        self.index, self.starts, self.named = index, starts, named

    def parts(self, node: Node, tree: Tree, make: Callable[..., Any] | None) -> list[Any]:
        """`node`'s parts, each child node made by `make` (`Node`), or as (data, first, last)."""
        index, get, starts, named = self.index, self.index.get, self.starts, self.named
        parts: list[Node | int] = []
        cursor = node.first
        for child in tree.children:
            cls = child.__class__
            if cls is PositionedTree:  # the project's trees carry their end tokens
                first = child._first
                if first is None:
                    continue
                last = child._last
                lo, hi = get(first.start_pos), get(last.start_pos)  # both kept tokens, nearly always
                if lo is None or hi is None:  # an end is a separator
                    lo, hi = _between(starts, first.start_pos, last.end_pos)
                if lo > hi:  # only separators
                    continue
                if cursor < lo:
                    parts.extend(range(cursor, lo))
                parts.append((child.data, lo, hi) if make is None else make(child.data, lo, hi, None, child, self))
                cursor = hi + 1
                continue
            if cls is Token or isinstance(child, Token):
                i = index[child.start_pos]
                if named is not None:
                    named.add(i)
                if cursor < i:
                    parts.extend(range(cursor, i))
                parts.append(i)
                cursor = i + 1
                continue
            first = getattr(child, "_first", _PLAIN)  # the project's trees carry their end tokens
            if first is _PLAIN:  # a plain lark tree (a formatter test's own grammar)
                meta = child.meta
                if getattr(meta, "empty", True):
                    continue
                lo, hi = _between(starts, meta.start_pos, meta.end_pos)
            elif first is None:
                continue
            else:
                last = child._last
                lo, hi = get(first.start_pos), get(last.start_pos)  # both kept tokens, nearly always
                if lo is None or hi is None:  # an end is a separator
                    lo, hi = _between(starts, first.start_pos, last.end_pos)
            if lo > hi:  # only separators
                continue
            if cursor < lo:
                parts.extend(range(cursor, lo))
            data = str(child.data)
            parts.append((data, lo, hi) if make is None else make(data, lo, hi, None, child, self))
            cursor = hi + 1
        if cursor <= node.last:
            parts.extend(range(cursor, node.last + 1))
        return parts


def _between(starts: list[int], start: int, end: int) -> tuple[int, int]:
    """The first and last kept tokens starting within [start, end)."""
    return bisect_left(starts, start), bisect_right(starts, end - 1) - 1


def _place_comments(src: Source, text: str) -> None:
    """A comment after code on its line trails that line's last token; any other comment leads
    the next token (or the end of the file, index len(tokens)). A blank line is noted on the
    token or comment it precedes."""
    found = comments(text)
    if not found:  # no comment to place: only the blank lines, from each token's line and the one before
        toks = src.tokens
        lines, ends = [t.line for t in toks[1:]], [t.end_line for t in toks[:-1]]
        src.blank.update(i for i, (line, end) in enumerate(zip(lines, ends, strict=True), 1) if line - end > 1)
        return
    line_starts = [0] + [m.end() for m in re.finditer("\n", text)]
    notes = [(line_starts[c.line - 1] + c.col - 1, c) for c in found]
    starts = [t.start_pos for t in src.tokens]
    events: list[tuple[int, int | Comment]] = []  # tokens and comments in source order: both lists are sorted
    done = 0
    for at, note in notes:
        upto = bisect_left(starts, at, done)
        events += zip(starts[done:upto], range(done, upto), strict=True)
        events.append((at, note))
        done = upto
    events += zip(starts[done:], range(done, len(starts)), strict=True)
    previous: int | None = None  # the line where the last token or comment ended
    last_token: int | None = None  # the token seen last, if nothing came after it on its line
    pending: list[Note] = []
    for _, what in events:
        if isinstance(what, int):
            tok = src.tokens[what]
            if previous is not None and tok.line - previous > 1:
                src.blank.add(what)
            if pending:
                src.leading[what], pending = pending, []
            previous = tok.end_line
            last_token = what
            continue
        body = what.text.rstrip()
        if last_token is not None and previous == what.line:
            src.trailing[last_token] = body
        else:
            pending.append(Note(body, previous is not None and what.line - previous > 1))
        previous = what.line
        last_token = None
    if pending:
        src.leading[len(src.tokens)] = pending
