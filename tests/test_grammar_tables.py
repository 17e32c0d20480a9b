"""grammar/tables.py: the stored parser tables match the grammar, load to the parser the grammar
builds, and are ignored when they do not match."""

from __future__ import annotations

import json
import os
from pathlib import Path

from lark import Token

from marionette_lang.grammar import parser, reference_parser
from marionette_lang.grammar.tables import GRAMMAR, TABLES, dump, key, load, main
from marionette_lang.grammar.trees import PositionedLark

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted({*ROOT.glob("examples/*.mar"), *ROOT.glob("marionette_lang/std/*.mar")})
UPDATE = os.environ.get("MARIONETTE_UPDATE_FIXTURES") == "1"


def test_the_stored_tables_are_the_grammar_s() -> None:
    """A grammar edited without `make grammar` still parses (built at start), only slower: say so."""
    if UPDATE:
        main()
    grammar = GRAMMAR.read_text(encoding="utf-8")
    assert json.loads(TABLES.read_text(encoding="utf-8"))["key"] == key(grammar), \
        "grammar/tables.json is stale: run `make grammar` (or MARIONETTE_UPDATE_FIXTURES=1)"
    assert TABLES.read_text(encoding="utf-8") == dump(grammar), "the stored tables are not what the grammar builds"


def test_the_parser_comes_from_them_and_parses_as_the_built_one() -> None:
    assert isinstance(parser(), PositionedLark) and parser().source_path == "<deserialized>"
    built = PositionedLark(GRAMMAR.read_text(encoding="utf-8"), parser="lalr", maybe_placeholders=False)
    for path in SOURCES:
        text = path.read_text(encoding="utf-8")
        mine, theirs = parser().parse_interactive(text), built.parse_interactive(text)
        toks: list[Token] = list(mine.iter_parse())
        assert [(t.type, t, t.start_pos) for t in toks] == [(t.type, t, t.start_pos) for t in theirs.iter_parse()]
        assert mine.feed_eof() == theirs.feed_eof() == reference_parser().parse(text), path


def test_tables_that_do_not_match_are_not_used(tmp_path: Path) -> None:
    grammar = GRAMMAR.read_text(encoding="utf-8")
    assert load(grammar) is not None
    assert load(grammar + "\n// edited\n") is None  # another grammar: another key
    stale = tmp_path / "tables.json"
    stale.write_text(TABLES.read_text(encoding="utf-8").replace(key(grammar), "0" * 64), encoding="utf-8")
    assert load(grammar, stale) is None
    stale.write_text('{"key": "' + key(grammar) + '", "tables": {"data": {}}}', encoding="utf-8")
    assert load(grammar, stale) is None  # the right key over a form lark does not read
    stale.write_text("not json", encoding="utf-8")
    assert load(grammar, stale) is None
    assert load(grammar, tmp_path / "missing.json") is None
