"""`marionette fmt`: one canonical layout for `.mar` files (docs/fmt.md).

`format_source(text, path)` returns the formatted text or raises `FormatError` carrying the
syntax diagnostics, so a caller (the CLI, a language server) prints or publishes them as it
does for `check`. Every result is re-parsed and compared with the input (tree, tokens,
comments) before it is returned, so a layout bug raises `FormatterBug` rather than changing
what a file means.
"""

from __future__ import annotations

from lark import Lark, Token, Tree
from lark.exceptions import UnexpectedInput

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.format.align import render
from marionette_lang.format.layout import Layout
from marionette_lang.format.model import SEP, build, tokens_and_tree
from marionette_lang.grammar import comments, parse, parser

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
    dropped, as the compiler reads files. Raises `FormatError` if `text` does not parse."""
    text = text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")
    lark = parser()
    try:
        toks, tree = tokens_and_tree(lark, text)
    except UnexpectedInput:
        diags = Diagnostics(sources={path: text})
        parse(text, path, diags)  # the parser's own report, as `check` prints it
        raise FormatError(diags) from None
    out = format_parsed(text, toks, tree)
    _same_meaning(text, toks, tree, out, lark)
    return out


def format_parsed(text: str, toks: list[Token], tree: Tree) -> str:
    """Format a text already parsed with every token kept (see `model.tokens_and_tree`)."""
    return render(Layout(build(text, toks, tree)).file())


def _same_meaning(text: str, toks: list[Token], tree: Tree, out: str, lark: Lark) -> None:
    try:
        toks2, tree2 = tokens_and_tree(lark, out)
    except UnexpectedInput as exc:
        raise FormatterBug(f"the formatted text does not parse: {exc}") from None
    if _shape(tree2) != _shape(tree) or _words(toks2) != _words(toks):
        raise FormatterBug("the formatted text means something else than the input")
    if [c.text.rstrip() for c in comments(out)] != [c.text.rstrip() for c in comments(text)]:
        raise FormatterBug("the formatted text lost or reordered a comment")


def _words(toks: list[Token]) -> list[tuple[str, str]]:
    return [(t.type, str(t)) for t in toks if t.type != SEP]


def _shape(tree: Tree | Token) -> object:
    if isinstance(tree, Token):
        return (tree.type, str(tree))
    return (str(tree.data), [_shape(c) for c in tree.children])
