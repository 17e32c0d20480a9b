"""The trees the parser builds: lark's, with positions, made in the reduce callbacks.

lark's `propagate_positions=True` and its child filtering cost more than the parse itself on a
large file; `PositionedLark` builds the same trees (tests/test_grammar.py compares them with
lark's own on every fixture) with cheaper callbacks. Two rewrites keep their shape while making
fewer nodes: an inlined rule whose every alternative is one kept symbol (`_seg_attr: parent |
length | ...`) passes its child up instead of wrapping it in a node its parent then unwraps, and
an inlined left-recursive list (`__x_star: __x_star item`) grows its own node in place, as lark
already grows its child list.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable

from lark import Lark, Token, Tree
from lark.grammar import Rule
from lark.tree import Meta

__all__ = ["PositionedLark", "PositionedTree", "UnsupportedGrammar", "pass_up"]


class PositionedTree(Tree):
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


def pass_up(children: list) -> object:
    """The callback of a unit inlined rule: its one child, which the parent keeps as its own.
    grammar/drive.py knows it by identity and skips the call."""
    return children[0]


def unit_rules(rules: list[Rule]) -> set[str]:
    """The inlined (`_name`) rules whose every alternative is exactly one kept symbol: a token
    the tree keeps, a named rule, or another such rule. Each always gives its parent one child."""
    by_origin: dict[str, list[Rule]] = defaultdict(list)
    for rule in rules:
        by_origin[str(rule.origin.name)].append(rule)
    unit: set[str] = set()
    changed = True
    while changed:
        changed = False
        for name, alternatives in by_origin.items():
            if name in unit or not name.startswith("_"):
                continue
            if all(_one_kept(rule, unit) for rule in alternatives):
                unit.add(name)
                changed = True
    return unit


def _one_kept(rule: Rule, unit: set[str]) -> bool:
    if len(rule.expansion) != 1:
        return False
    sym = rule.expansion[0]
    if sym.is_term:
        return bool(rule.options.keep_all_tokens or not sym.filter_out)
    return not sym.name.startswith("_") or sym.name in unit


def tree_builder(rule: Rule, unit: set[str]) -> Callable[[list], object]:
    """The reduce callback for `rule`: lark's child filtering and tree building in one step,
    plus positions (`unit` from `unit_rules`).

    It builds the tree lark builds with `maybe_placeholders=False` (keywords and `_`
    terminals dropped, `_rule` children inlined), with the positions of
    `propagate_positions=True`, at a fraction of that option's cost (it was most of the
    front end's budget over a bare parse: bench row c checks both against lark's own).
    `data` is a plain `str` rather than lark's `Token`, whose `==` runs in Python, so the
    compiler's many `tree.data == "..."` tests stay cheap.
    """
    name = str(rule.origin.name)
    if name in unit:
        return pass_up
    keep_all = rule.options.keep_all_tokens
    include = [(i, not sym.is_term and sym.name.startswith("_") and sym.name not in unit)
               for i, sym in enumerate(rule.expansion) if keep_all or not (sym.is_term and sym.filter_out)]
    if not rule.expansion:
        def build_empty(children: list) -> Tree:
            return PositionedTree(name, children)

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
            return PositionedTree(name, children, None, first, last)

        return build_all

    if name.startswith("_") and include and include[0] == (0, True) and rule.expansion[0] == rule.origin:
        tail = include[1:]

        def build_grow(children: list) -> Tree:
            grown = children[0]
            first = grown._first
            c = children[-1]
            last = c if isinstance(c, Token) else c._last
            if first is None or last is None:
                first, last = _ends(children)
            kept = grown.children
            for i, expand in tail:
                if expand:
                    kept += children[i].children
                else:
                    kept.append(children[i])
            grown._first, grown._last = first, last
            return grown

        return build_grow

    if len(include) == 1 and not include[0][1]:  # `"parent" _ref`, `"length" NUMBER`: one kept child
        only = include[0][0]

        def build_one(children: list) -> Tree:
            c = children[0]
            first = c if isinstance(c, Token) else c._first
            c = children[-1]
            last = c if isinstance(c, Token) else c._last
            if first is None or last is None:
                first, last = _ends(children)
            return PositionedTree(name, [children[only]], None, first, last)

        return build_one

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
        return PositionedTree(name, kept, None, first, last)

    return build


class UnsupportedGrammar(Exception):
    """The grammar uses a lark feature `tree_builder` does not reproduce."""


class PositionedLark(Lark):
    """A LALR parser building its trees with `tree_builder`."""

    def _prepare_callbacks(self) -> None:
        super()._prepare_callbacks()
        rules = [key for key in self._callbacks if isinstance(key, Rule)]
        if any(r.alias or r.options.expand1 or r.options.template_source for r in rules):
            raise UnsupportedGrammar("tree_builder handles neither aliases, `?rule`s nor templates")
        unit = unit_rules(rules)
        for rule in rules:
            self._callbacks[rule] = tree_builder(rule, unit)
