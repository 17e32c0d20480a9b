"""grammar/spacing.py, `fmt`'s one-pass meaning check, against the parser itself: wherever it says
two texts differ only in spacing no token sees, both parse to the same tree and the same words."""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from lark import Lark
from lark.exceptions import UnexpectedInput

from marionette_lang.format import format_source
from marionette_lang.format.model import SEP, tokens_and_tree
from marionette_lang.grammar import parser
from marionette_lang.grammar.spacing import applies, same_spacing

ROOT = Path(__file__).resolve().parent.parent
PATHS = sorted({*ROOT.glob("examples/*.mar"), *ROOT.glob("marionette_lang/std/*.mar"),
                *ROOT.glob("tests/fixtures/**/*.mar")})
SOURCES = [text for p in PATHS if (text := p.read_bytes().decode("utf-8", "replace")) == p.read_bytes().decode(
    "utf-8", "ignore")]  # the fixtures that are not UTF-8 test the reader, not this
# What a careless layout could put between words, or take away: blanks, tabs, form feeds,
# newlines, blank lines, `;`, a line continuation, a comment.
EDITS = [" ", "  ", "\t", "\f", "\n", "\n\n", "\n  \n", ";", " ; ", "\\\n", " \\\n", "# x\n", "  # x\n", ""]


def _meaning(text: str) -> tuple[object, list[tuple[str, str]]] | None:
    """The parse tree and the words (separators aside) of `text` by lark's own loop, None if it
    does not parse."""
    try:
        toks, tree = tokens_and_tree(parser(), text)
    except UnexpectedInput:
        return None
    return tree, [(t.type, str(t)) for t in toks if t.type != SEP]


def test_the_grammar_qualifies() -> None:
    """The project's grammar meets the module's conditions, so `fmt` takes the fast path."""
    assert applies(parser())


def test_another_grammar_does_not() -> None:
    """A word that may hold a blank (or a pattern reading past its match) rules the check out."""
    spaced = Lark('start: WORD+\nWORD: /[a-z]+( [a-z]+)?/\n%ignore /[ \\t\\f]+/\n', parser="lalr")
    bounded = Lark('start: WORD+\nWORD: /[a-z]+\\b/\n%ignore /[ \\t\\f]+/\n', parser="lalr")
    assert not applies(spaced) and not applies(bounded)


def test_blank_runs_and_separators_must_be_what_trees_drop() -> None:
    """The five known patterns in a grammar of their own: the check applies while the blank run is
    ignored and the separator dropped from trees, and not once either is a token a tree keeps."""
    def grammar(blanks: str, sep: str) -> Lark:
        return Lark(f"""
            start: (WORD | STRING | {sep})*
            WORD: /[a-z]+/
            STRING: /"[^"\\n]*"/
            COMMENT: /#[^\\n]*/
            {sep}: /(?:(?:#[^\\n]*)?(?:\\r?\\n|;)[ \\t]*)+/
            WS: /[ \\t\\f]+/
            %ignore /\\\\\\r?\\n/
            %ignore COMMENT
            {blanks}
        """, parser="lalr")

    assert applies(grammar("%ignore WS", "_SEP"))
    assert not applies(grammar("start2: WS", "_SEP"))  # the blank run a token (of a rule of its own)
    assert not applies(grammar("%ignore WS", "SEP"))  # separators kept in the tree


@pytest.mark.parametrize(("a", "b"), [
    ("class c {\n  segment s parent root length 1cm\n}\n", "class c {\nsegment   s parent  root length 1cm\n\n\n}\n"),
    ("use\tstd.human\n", "use\t \tstd.human\n"),  # a run keeps its first character
    ("pose p for c {\n  s x 10deg  # why\n}\n", "pose p for c {\n    s x 10deg # why\n}\n"),
])
def test_spacing_alone_is_the_same(a: str, b: str) -> None:
    assert same_spacing(a, b)
    assert _meaning(a) is not None and _meaning(a) == _meaning(b)


@pytest.mark.parametrize(("a", "b"), [
    ("segment s parent root\n", "segment s parentroot\n"),  # two words glued
    ('label "a  b"\n', 'label "a b"\n'),  # a string's inside
    ("x 1\n# c\n", "x 1\n# d\n"),  # a comment's text
    ("x 1\n# c\n", "x 1\n \f# c\n"),  # a form feed ends a separator: the comment is then no separator
    ("a \\\n\nb\n", "a \\\nb\n"),  # a continuation's newline is no blank line
    ("a ; b\n", "a\nb\n"),  # `;` for a newline: the re-lex judges that
    ("a\r\nb\n", "a\r\nb\n"),  # carriage returns are not compared here
    ("a b\n", "a\nb\n"),  # a newline where a blank was
    ("a b\n", "a\tb\n"),  # a run that starts otherwise: left to the re-lex, though alike
])
def test_anything_else_is_left_to_the_re_lex(a: str, b: str) -> None:
    assert not same_spacing(a, b)


def test_formatted_sources_mostly_take_the_fast_path() -> None:
    """Every source the project ships, formatted: where the check says "spacing only", the parse
    agrees; and it says so for most of them (else `fmt` would re-lex everything again)."""
    fast = 0
    parsed = [text for text in SOURCES if _meaning(text) is not None]
    for text in parsed:
        out = format_source(text)
        if same_spacing(text, out):
            fast += 1
            assert _meaning(out) == _meaning(text), text
    assert fast >= len(parsed) // 2, (fast, len(parsed))


def test_random_spacing_edits_never_fool_it() -> None:
    """Thousands of seeded edits between and inside words of real sources: each pair the check
    calls alike parses alike (the parser is the judge); both answers occur many times."""
    rng = random.Random(13)
    said = {True: 0, False: 0}
    texts = [t for t in SOURCES if _meaning(t) is not None and len(t) < 20_000]
    for _ in range(3000):
        text = rng.choice(texts)
        edited = text
        for _ in range(rng.randint(1, 3)):
            at = rng.randrange(len(edited) + 1)
            if rng.random() < 0.6:  # beside spacing already there, where an edit more often keeps the meaning
                at = edited.find(rng.choice(" \n"), at) + 1
            cut = rng.choice([0, 0, 1, 2])
            removed = edited[at:at + cut]
            if cut and not removed.isspace() and removed not in (";", "\\"):
                cut = 0  # mostly spacing edits; a word's own characters stay
            edited = edited[:at] + rng.choice(EDITS) + edited[at + cut:]
        verdict = same_spacing(text, edited)
        said[verdict] += 1
        if verdict:
            assert _meaning(edited) == _meaning(text), (text, edited)
    assert said[True] >= 300 and said[False] >= 300, said
