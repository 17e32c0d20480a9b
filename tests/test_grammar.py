"""Grammar fixtures as files (as in lark's own tests).

valid/*.mar must parse to the tree in the sibling .tree file (regenerate after a deliberate
grammar change with `python -m tests.test_grammar`); invalid/*.mar must fail at the
position and with the message in their `# expect: LINE:COL message` line.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.grammar import parse

FIXTURES = Path(__file__).parent / "fixtures" / "grammar"
VALID = sorted((FIXTURES / "valid").glob("*.mar"))
INVALID = sorted((FIXTURES / "invalid").glob("*.mar"))


def _tree(path: Path) -> str:
    diags = Diagnostics()
    parsed = parse(path.read_text(encoding="utf-8"), path.name, diags)
    assert parsed is not None, "\n".join(diags.render(d) for d in diags.items)
    return parsed.tree.pretty()


@pytest.mark.parametrize("path", VALID, ids=lambda p: p.stem)
def test_valid_fixture_parses_to_its_tree(path: Path) -> None:
    assert _tree(path) == path.with_suffix(".tree").read_text(encoding="utf-8")


@pytest.mark.parametrize("path", INVALID, ids=lambda p: p.stem)
def test_invalid_fixture_reports_its_error(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    expect = re.search(r"# expect: (\d+):(\d+) (.+)", text)
    assert expect, "fixture lacks an expect line"
    diags = Diagnostics(sources={path.name: text})
    assert parse(text, path.name, diags) is None
    assert [d.code for d in diags.items] == ["E001"]
    diag = diags.items[0]
    assert diag.span is not None
    assert (diag.span.line, diag.span.col) == (int(expect.group(1)), int(expect.group(2)))
    assert expect.group(3) in diag.message
    rendered = diags.render(diag)
    assert rendered.startswith(f"{path.name}:{expect.group(1)}:{expect.group(2)}: error[E001]: ")
    assert "^" in rendered.splitlines()[2]


def test_comments_are_kept_with_positions() -> None:
    text = '# head\nclass c { # after brace\n  # alone\n  stature 1m  # trailing\n}\nuse "a#b.mar" # end'
    parsed = parse(text, "c.mar", Diagnostics())
    assert parsed is not None
    got = [(c.text, c.line, c.col) for c in parsed.comments]
    assert got == [("# head", 1, 1), ("# after brace", 2, 11), ("# alone", 3, 3),
                   ("# trailing", 4, 15), ("# end", 6, 15)]


def test_hash_inside_a_string_is_not_a_comment() -> None:
    parsed = parse('use "colour#7a4b3a.mar"\n', "s.mar", Diagnostics())
    assert parsed is not None
    assert not parsed.comments
    assert str(parsed.tree.children[0].children[0]) == '"colour#7a4b3a.mar"'


def _shape(tree: object) -> object:
    """A tree as nested tuples of rule names, token texts and positions."""
    from lark import Token, Tree

    if isinstance(tree, Token):
        return (tree.type, str(tree), tree.line, tree.column)
    assert isinstance(tree, Tree)
    meta = tree.meta
    where = None if getattr(meta, "empty", True) else (meta.line, meta.column, meta.end_line, meta.end_column)
    return (str(tree.data), where, tuple(_shape(c) for c in tree.children))


SOURCES = [*VALID, *sorted((FIXTURES.parent.parent.parent / "examples").glob("*.mar")),
           FIXTURES.parent.parent.parent / "marionette_lang" / "std" / "human.mar"]


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: p.stem)
def test_fast_tree_builder_equals_lark_propagate_positions(path: Path) -> None:
    """The front end builds trees itself for speed; lark's own option is the judge."""
    from marionette_lang.grammar import parser, reference_parser

    text = path.read_text(encoding="utf-8")
    assert _shape(parser().parse(text)) == _shape(reference_parser().parse(text))


if __name__ == "__main__":  # regenerate the .tree files
    for fixture in VALID:
        fixture.with_suffix(".tree").write_text(_tree(fixture), encoding="utf-8")
        print("wrote", fixture.with_suffix(".tree"), file=sys.stderr)
