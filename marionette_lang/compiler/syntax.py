"""Small helpers for reading lark trees: spans, names and token lists."""

from __future__ import annotations

from lark import Token, Tree

from marionette_lang.core.diagnostics import Span


def span(path: str, item: Tree | Token) -> Span:
    if isinstance(item, Token):
        line, col = item.line or 1, item.column or 1
        return Span(path, line, col, item.end_line or line, item.end_column or col + len(item))
    first = getattr(item, "_first", None)  # the grammar's trees know their end tokens: no Meta made
    if first is not None:
        last = item._last  # type: ignore[attr-defined]
        return Span(path, first.line, first.column, last.end_line, last.end_column)
    meta = item.meta
    if getattr(meta, "empty", True):
        return Span(path, 1, 1, 1, 2)
    return Span(path, meta.line, meta.column, meta.end_line, meta.end_column)


def head_span(path: str, tree: Tree) -> Span:
    """The span of a declaration's first line, so carets do not cover whole blocks."""
    full = span(path, tree)
    name = first_token(tree)
    if name is not None and name.end_line == full.line:
        return Span(path, full.line, full.col, full.line, name.end_column or full.col + 1)
    return full


def first_token(tree: Tree) -> Token | None:
    for child in tree.children:
        if isinstance(child, Token):
            return child
    return None


def tokens(tree: Tree) -> list[Token]:
    return [c for c in tree.children if isinstance(c, Token)]


def subtrees(tree: Tree) -> list[Tree]:
    return [c for c in tree.children if isinstance(c, Tree)]


def child(tree: Tree, data: str) -> Tree | None:
    for c in tree.children:
        if isinstance(c, Tree) and c.data == data:
            return c
    return None
