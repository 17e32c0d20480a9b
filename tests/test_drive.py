"""The one-loop driver (grammar/drive.py) against lark's own parser: the same tokens with the
same positions, the same trees with the same positions, and a refusal exactly where lark raises."""

from __future__ import annotations

import random
import re
from pathlib import Path

import pytest
from lark import Token, Tree
from lark.exceptions import UnexpectedInput

from marionette_lang.grammar import driver, parser, reference_parser, tree_and_tokens

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted({*ROOT.glob("examples/*.mar"), *ROOT.glob("marionette_lang/std/*.mar"),
                  *ROOT.glob("tests/fixtures/**/*.mar")})
TOKEN_FIELDS = ("type", "value", "start_pos", "line", "column", "end_line", "end_column", "end_pos")
META_FIELDS = ("empty", "line", "column", "end_line", "end_column", "start_pos", "end_pos")


def _lark_tokens(text: str) -> tuple[list[Token], Tree]:
    interactive = parser().parse_interactive(text)
    toks = list(interactive.iter_parse())
    return toks, interactive.feed_eof()


def _assert_same(text: str) -> None:
    mine: list[Token] = []
    tree = driver().parse(text, mine)
    toks, lark_tree = _lark_tokens(text)
    assert tree is not None
    assert [[getattr(t, f) for f in TOKEN_FIELDS] for t in mine] == [[getattr(t, f) for f in TOKEN_FIELDS]
                                                                     for t in toks]
    assert all(type(t) is Token for t in mine)
    ref = reference_parser().parse(text)
    assert tree == lark_tree == ref
    for a, b in zip(tree.iter_subtrees(), ref.iter_subtrees(), strict=True):
        assert [getattr(a.meta, f, None) for f in META_FIELDS] == [getattr(b.meta, f, None) for f in META_FIELDS]


def _parses(text: str) -> bool:
    try:
        parser().parse(text)
    except UnexpectedInput:
        return False
    return True


def test_the_driver_is_in_use() -> None:
    """A lark release that moved the tables would silently fall back to lark's loop: say so here."""
    assert driver() is not None


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_same_tokens_and_trees_as_lark(path: Path) -> None:
    text = path.read_bytes().decode("utf-8", errors="replace")
    if not _parses(text):
        assert driver().parse(text) is None
        return
    _assert_same(text)


def test_odd_but_valid_text() -> None:
    """Line continuations, CRs before newlines, `;`, tabs, form feeds and comments everywhere."""
    text = ("# head\r\nclass c {\t# a class\n  segment s parent root \\\n length 1cm ; segment t parent s"
            " length\f2cm\n\n\n}\n# tail")
    _assert_same(text)


def test_refuses_exactly_where_lark_raises() -> None:
    """Mutations of every source (a character dropped, doubled or replaced): the driver gives
    lark's tree when lark parses, None when lark raises, and `tree_and_tokens` raises lark's error."""
    rng = random.Random(13)
    texts = [p.read_bytes().decode("utf-8", errors="replace") for p in SOURCES]
    checked = refused = 0
    for _ in range(400):
        text = rng.choice(texts)
        if not text:
            continue
        i = rng.randrange(len(text))
        choice = rng.randrange(3)
        mutated = (text[:i] + text[i + 1:] if choice == 0 else text[:i] + text[i] + text[i:] if choice == 1
                   else text[:i] + rng.choice("{}:;.,#\"\n x1(") + text[i + 1:])
        ok = _parses(mutated)
        got = driver().parse(mutated)
        if ok:
            assert got == parser().parse(mutated)
        else:
            assert got is None
            with pytest.raises(UnexpectedInput):
                tree_and_tokens(mutated)
            refused += 1
        checked += 1
    assert checked > 350 and refused > 60


def test_kept_tokens_are_undone_on_refusal() -> None:
    """`tree_and_tokens(text, keep)` on a text the driver refuses keeps only lark's tokens."""
    keep: list[Token] = []
    with pytest.raises(UnexpectedInput):
        tree_and_tokens("class c {\n  segment s parent root length 1cm\n  segment }\n", keep)
    assert [str(t) for t in keep][:4] == ["class", "c", "{", "\n  "]


def test_same_tokens_is_a_parse_without_the_parser() -> None:
    """`same_tokens` accepts a text that re-lexes, state by state, to the same tokens (separators
    may differ: a `;` for a newline, more blank lines, comments moved), and refuses any other."""
    text = "class c {\n  segment s parent root length 1cm ; segment t parent s length 2cm\n}\n"
    keep: list[Token] = []
    states: list[int] = []
    assert driver().parse(text, keep, states) is not None and len(states) == len(keep)
    same = driver().same_tokens
    assert same("class  c {\n\n  segment s parent root   length 1cm\n  segment t parent s length 2cm # x\n}\n",
                keep, states, "_SEP")
    assert not same(text.replace("length 2cm", "length 3cm"), keep, states, "_SEP")
    assert not same(text.replace("parent s", "parent root"), keep, states, "_SEP")
    assert not same(text + "class d {}\n", keep, states, "_SEP")
    assert not same(text.replace("}\n", ""), keep, states, "_SEP")
    assert not same(text.replace(" ; ", " "), keep, states, "_SEP")  # a separator lost: two statements run on


def test_may_start_with_reads_patterns_and_stays_conservative() -> None:
    from marionette_lang.grammar.firsts import may_start_with

    assert may_start_with(r"[a-z_][a-z0-9_]*", 0, "a") and not may_start_with(r"[a-z_][a-z0-9_]*", 0, " ")
    sep = r"(?:(?:#[^\n]*)?(?:\r?\n|;)[ \t]*)+"
    assert may_start_with(sep, 0, "#") and may_start_with(sep, 0, ";") and may_start_with(sep, 0, "\n")
    assert not may_start_with(sep, 0, " ") and not may_start_with(sep, 0, "\t")
    assert may_start_with(r"[^a]", 0, " ") and not may_start_with(r"[^ ]x", 0, " ")
    assert may_start_with(r"\s", 0, "\t") and not may_start_with(r"\d+", 0, " ")
    assert may_start_with(r"(?=a)b", 0, " ")  # a lookahead is not followed: "may"
    assert may_start_with(r"x*", 0, " ")  # may match empty: "may"
    assert may_start_with(r"A", re.IGNORECASE, "a")


def test_blank_runs_are_skipped_only_where_exact() -> None:
    fast = driver()
    assert fast._blank == " \t\f"  # no terminal of the grammar but the ignored blank run starts so
    _assert_same("class c {\t\f  segment   s \t parent\troot  length 1cm  \n  segment t parent s length 2cm}\n")
    _assert_same("pose p  for c {\n  s   x \t 10deg   at 1m 2m 3m  \n}\n")


def test_unit_and_left_recursive_rules_make_lark_s_trees() -> None:
    """The rewrites of grammar/trees.py on a grammar of their own: a unit inlined rule of unit
    inlined rules, a list grown in place, and an inlined rule that is not unit, all equal to
    lark's own `propagate_positions=True` trees."""
    from lark import Lark

    from marionette_lang.grammar.trees import PositionedLark, unit_rules

    grammar = """
        start: _item*
        _item: _word | pair | list
        _word: NAME | NUMBER
        pair: NAME "=" _word
        list: "[" _elems? "]"
        _elems: _word ("," _word)*
        NAME: /[a-z]+/
        NUMBER: /[0-9]+/
        %ignore " "
    """
    fast = PositionedLark(grammar, parser="lalr", maybe_placeholders=False)
    ref = Lark(grammar, parser="lalr", propagate_positions=True, maybe_placeholders=False)
    assert {"_item", "_word"} <= unit_rules(fast.rules) and "_elems" not in unit_rules(fast.rules)
    for text in ["", "a", "a 1 b=2 [1, x, 3] [] c=d", "[a] [b, c] q=1 7"]:
        mine, theirs = fast.parse(text), ref.parse(text)
        assert mine == theirs
        for a, b in zip(mine.iter_subtrees(), theirs.iter_subtrees(), strict=True):
            assert [getattr(a.meta, f, None) for f in META_FIELDS] == [getattr(b.meta, f, None) for f in META_FIELDS]
