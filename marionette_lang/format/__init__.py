"""`marionette fmt`: one canonical layout for `.mar` files (docs/fmt.md).

`format_source(text, path)` returns the formatted text or raises `FormatError` carrying the
syntax diagnostics, so a caller (the CLI, a language server) prints or publishes them as it
does for `check`. Every result is checked against the input before it is returned (the same
words with only spacing no token sees changed, grammar/spacing.py; else re-lexed or re-parsed and
compared: tree, tokens, comments), so a layout bug raises `FormatterBug` rather than changing
what a file means.
"""

from __future__ import annotations

from collections.abc import Iterator
from itertools import zip_longest

from lark import Token, Tree
from lark.exceptions import UnexpectedInput

from marionette_lang.compiler.collector import paused
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.format.align import render
from marionette_lang.format.layout import Layout
from marionette_lang.format.model import SEP, build, tokens_and_tree
from marionette_lang.grammar import comments, driver, parse, parser, spacing

__all__ = ["FormatError", "FormatterBug", "format_source"]


class FormatError(Exception):
    """The input does not parse; `diagnostics` holds the error (with the source, for carets)."""

    def __init__(self, diagnostics: Diagnostics) -> None:
        super().__init__("\n".join(diagnostics.render(d) for d in diagnostics.items))
        self.diagnostics = diagnostics


class FormatterBug(AssertionError):
    """The layout would have changed the file's meaning or lost a comment (a bug in fmt)."""


def format_source(text: str, path: str = "<string>") -> str:
    """`text` in the canonical layout. Newlines are normalised to `\\n` and a byte-order mark
    dropped, as the compiler reads files. Raises `FormatError` if `text` does not parse.
    The cyclic collector is paused meanwhile, as for a compile (compiler.collector): the trees,
    tokens and layout only grow until the text is out, and its passes over them grew as size squared."""
    with paused():
        return _format(text, path)


def _format(text: str, path: str) -> str:
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    states: list[int] = []
    try:
        toks, tree = tokens_and_tree(None, text, states)
    except UnexpectedInput:
        diags = Diagnostics(sources={path: text})
        parse(text, path, diags)  # the parser's own report, as `check` prints it
        raise FormatError(diags) from None
    out = format_parsed(text, toks, tree)
    _same_meaning(text, toks, tree, out, states)
    return out


def format_parsed(text: str, toks: list[Token], tree: Tree) -> str:
    """Format a text already parsed with every token kept (see `model.tokens_and_tree`)."""
    return render(Layout(build(text, toks, tree)).file())


def _same_meaning(text: str, toks: list[Token], tree: Tree, out: str, states: list[int] | None = None) -> None:
    if out == text:  # already formatted (as `fmt --check` mostly finds): the same text means the same
        return
    if spacing.applies(parser()) and spacing.same_spacing(text, out):
        # Only spacing no token sees differs, strings and comments verbatim (grammar/spacing.py): the
        # same tokens, so the same parse, in a few passes of C over the text instead of a re-lex.
        return
    fast = driver()
    if states and fast is not None and fast.same_tokens(out, toks, states, SEP):
        # The same tokens, lexed as the parse lexed them: the same parse, so the same tree and words
        # (grammar/drive.py `same_tokens`); only the comments are left to compare.
        _same_comments(text, out)
        return
    try:
        toks2, tree2 = tokens_and_tree(None, out)
    except UnexpectedInput as exc:
        raise FormatterBug(f"the formatted text does not parse: {exc}") from None
    if not _same_tree(tree2, tree) or any(a != b for a, b in zip_longest(_words(toks2), _words(toks))):
        raise FormatterBug("the formatted text means something else than the input")
    _same_comments(text, out)


def _same_comments(text: str, out: str) -> None:
    if [c.text.rstrip() for c in comments(out)] != [c.text.rstrip() for c in comments(text)]:
        raise FormatterBug("the formatted text lost or reordered a comment")


def _words(toks: list[Token]) -> Iterator[tuple[str, str]]:
    return ((t.type, str(t)) for t in toks if t.type != SEP)


def _same_tree(a: Tree | Token, b: Tree | Token) -> bool:
    """Equal node names, and equal tokens (type and text), walked side by side: no copy of either
    tree is built, and no recursion, so a long or deep file costs its size once."""
    stack: list[tuple[Tree | Token, Tree | Token]] = [(a, b)]
    while stack:
        x, y = stack.pop()
        if isinstance(x, Token) or isinstance(y, Token):
            if not (isinstance(x, Token) and isinstance(y, Token) and x.type == y.type and str(x) == str(y)):
                return False
        elif str(x.data) != str(y.data) or len(x.children) != len(y.children):
            return False
        else:
            stack.extend(zip(x.children, y.children, strict=True))
    return True
