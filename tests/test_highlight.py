"""Syntax highlighting: the Pygments lexer and the TextMate grammar (docs/editors.md).

The grammar is the oracle: its word literals are the keyword set, and lark's own contextual
lexer says, token by token, what each word of every parseable `.mar` file in the repository
is (a keyword, a name, a number...), which the Pygments lexer must agree with. The TextMate
grammar is run by a small begin/end matcher below and must give every character the scope
of its Pygments token.
"""

from __future__ import annotations

import json
import plistlib
import re
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest
from lark import Lark
from pygments.lexers import get_lexer_by_name, get_lexer_for_filename, guess_lexer
from pygments.token import Comment, Error, Keyword, Name, Number, Operator, Punctuation, String, Whitespace
from pygments.token import _TokenType as TokenType

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.grammar import GRAMMAR, parse
from marionette_lang.highlight import MarionetteLexer
from marionette_lang.highlight.textmate import JSON_NAME, PLIST_NAME, rendered
from marionette_lang.highlight.vocabulary import KEYWORDS, keyword_kind, scope

ROOT = Path(__file__).resolve().parents[1]
TEXTMATE = ROOT / "editors" / "textmate"
SHIPPED = sorted([*(ROOT / "examples").glob("*.mar"), *(ROOT / "marionette_lang" / "std").glob("*.mar")])
FIXTURES = sorted((ROOT / "tests" / "fixtures").rglob("*.mar"))
SAMPLE = """marionette 1
use "lib/humans.mar" as humans
use std.human
pose wave_up : humans.wave for humans.human { left_arm x 10deg; root at 0m 0m 1m z 90deg }
script s for humans.human { key humans.rest then 3 ease in_out; key wave_up hold }
scene sc { figure f : humans.female_50 { play humans.s from 0; take "t.mtake" via humans.suit offset 2 from 3 } }
"""


def _text(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        return None


def _parses(text: str) -> bool:
    return parse(text, "t.mar", Diagnostics()) is not None


PARSEABLE = {str(p.relative_to(ROOT)): t for p in SHIPPED + FIXTURES if (t := _text(p)) is not None and _parses(t)}
PARSEABLE["sample"] = SAMPLE


def grammar_keywords() -> set[str]:
    """The word literals of the .lark file: strings outside `//` comments and `/regex/`s."""
    text = re.sub(r"//[^\n]*", "", GRAMMAR.read_text(encoding="utf-8"))
    text = re.sub(r"/(?:[^/\\\n]|\\.)+/[imslux]*", "", text)
    return {s for s in re.findall(r'"([^"\n]*)"', text) if re.fullmatch(r"[a-z_]+", s)}


def lex(text: str) -> list[tuple[int, TokenType, str]]:
    return list(MarionetteLexer().get_tokens_unprocessed(text))


# ---- the Pygments lexer -------------------------------------------------------


def test_keyword_extraction_sees_the_whole_grammar() -> None:
    words = grammar_keywords()
    assert {"marionette", "use", "as", "segment", "derive", "hold", "x", "lon", "viewbox"} <= words
    lark_words = {t.pattern.value for t in Lark(GRAMMAR.read_text(encoding="utf-8"), parser="lalr").terminals
                  if t.pattern.type == "str" and t.pattern.value.isalpha()}
    assert lark_words <= words


def test_lexer_keywords_are_the_grammars() -> None:
    mine = {w for words in KEYWORDS.values() for w in words}
    assert grammar_keywords() - mine == set(), "add the grammar's new keywords to highlight/vocabulary.py"
    assert mine - grammar_keywords() == set(), "a keyword the grammar no longer has"


@pytest.mark.parametrize("word", sorted(grammar_keywords()))
def test_every_grammar_keyword_lexes_as_a_keyword(word: str) -> None:
    got = [(t, v) for _, t, v in lex(word) if t is not Whitespace]
    assert len(got) == 1 and got[0][1] == word and got[0][0] in Keyword, got
    assert got[0][0] is keyword_kind(word)


def test_shipped_files_all_parse() -> None:
    assert SHIPPED and all(str(p.relative_to(ROOT)) in PARSEABLE for p in SHIPPED)


@pytest.mark.parametrize("name", sorted(PARSEABLE))
def test_lexes_without_error_tokens(name: str) -> None:
    text = PARSEABLE[name]
    toks = lex(text)
    assert "".join(v for _, _, v in toks) == text
    assert [(i, v) for i, t, v in toks if t in Error] == []


@cache
def _lark() -> Lark:
    return Lark(GRAMMAR.read_text(encoding="utf-8"), parser="lalr")


def _expected(kind: str, value: str) -> TokenType:
    if kind in ("NAME", "QNAME"):
        return Name
    if kind == "NUMBER":
        return Number
    if kind == "STRING":
        return String
    return Keyword if value in grammar_keywords() else Punctuation


@pytest.mark.parametrize("name", sorted(PARSEABLE))
def test_agrees_with_the_parsers_lexer(name: str) -> None:
    text = PARSEABLE[name]
    starts = {i: t for i, t, v in lex(text)}
    interactive = _lark().parse_interactive(text)
    wrong = []
    for tok in interactive.iter_parse():
        if tok.type == "_SEP":
            continue
        want, got = _expected(tok.type, str(tok)), starts.get(tok.start_pos)
        ok = got is not None and (got in Operator or got in Punctuation if want is Punctuation else got in want)
        if not ok or (want is Name and got in Keyword):
            wrong.append((tok.line, tok.column, str(tok), tok.type, got))
    interactive.feed_eof()
    assert wrong == []


def test_contextual_words_and_dotted_names() -> None:
    text = "segment rest parent root\npose key for limit { scene y 2deg }\nfigure f : humans.female_50 { via offset }"
    got = [(t, v) for _, t, v in lex(text) if t is not Whitespace]
    assert got[:4] == [(Keyword.Declaration, "segment"), (Name.Variable, "rest"), (Keyword, "parent"),
                       (Name.Variable, "root")]
    assert (Name.Function, "key") in got and (Name.Class, "limit") in got and (Name.Variable, "scene") in got
    assert got[-8:-3] == [(Punctuation, ":"), (Name.Namespace, "humans"), (Punctuation, "."),
                          (Name.Class, "female_50"), (Punctuation, "{")]
    assert got[-3:-1] == [(Keyword, "via"), (Name.Function, "offset")]


def test_numbers_units_strings_comments_and_operators() -> None:
    text = 'rate 120Hz speed 1.3m/s 10deg -30cm 0.5 12 1e3 frames 0..59 led 1 -> arm "a#b" # note'
    got = [(t, v) for _, t, v in lex(text) if t is not Whitespace and t not in Keyword.Namespace]
    assert got == [
        (Keyword, "rate"), (Number.Integer, "120"), (Keyword.Type, "Hz"), (Name, "speed"), (Number.Float, "1.3"),
        (Keyword.Type, "m/s"), (Number.Integer, "10"), (Keyword.Type, "deg"), (Number.Integer, "-30"),
        (Keyword.Type, "cm"), (Number.Float, "0.5"), (Number.Integer, "12"), (Number.Float, "1e3"),
        (Keyword, "frames"), (Number.Integer, "0"), (Operator, ".."), (Number.Integer, "59"), (Keyword, "led"),
        (Number.Integer, "1"), (Operator, "->"), (Name.Variable, "arm"), (String.Double, '"a#b"'),
        (Comment.Single, "# note"),
    ]


def _unexpected_character(text: str) -> tuple[int, int] | None:
    """Where the parser finds a character no token starts with, if it does."""
    diags = Diagnostics()
    parse(text, "t.mar", diags)
    diag = diags.items[0] if diags.items else None
    if diag is None or diag.span is None or "unexpected character" not in diag.message:
        return None
    return diag.span.line, diag.span.col


BAD_CHARACTERS = [p for p in FIXTURES if (t := _text(p)) is not None and _unexpected_character(t)]


def test_bad_character_fixtures_exist() -> None:
    assert len(BAD_CHARACTERS) >= 3


@pytest.mark.parametrize("path", BAD_CHARACTERS, ids=lambda p: p.stem)
def test_an_unexpected_character_is_an_error_token(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    where = _unexpected_character(text)
    assert where is not None
    offset = sum(len(line) + 1 for line in text.split("\n")[: where[0] - 1]) + where[1] - 1
    assert any(t in Error and i <= offset < i + len(v) for i, t, v in lex(text))


def test_pygments_finds_the_plugin_by_alias_filename_and_content() -> None:
    assert isinstance(get_lexer_by_name("mar"), MarionetteLexer)
    assert isinstance(get_lexer_for_filename("duet.mar"), MarionetteLexer)
    assert isinstance(guess_lexer("# a comment\nmarionette 1\nuse std.human\n"), MarionetteLexer)


def test_pygmentize_finds_the_lexer() -> None:
    pygmentize = Path(sys.executable).with_name("pygmentize")
    wave = str(ROOT / "examples" / "wave.mar")
    for args in (["-l", "marionette", "-f", "html", wave], ["-l", "mar", "-f", "html", wave], ["-f", "html", wave]):
        out = subprocess.run([str(pygmentize), *args], capture_output=True, text=True, check=True).stdout
        assert '<span class="kd">pose</span>' in out and 'class="err"' not in out
    named = subprocess.run([str(pygmentize), "-N", wave], capture_output=True, text=True, check=True).stdout
    assert named.strip() == "marionette"


# ---- the TextMate grammar -----------------------------------------------------


def _grammar() -> dict:
    return json.loads((TEXTMATE / JSON_NAME).read_text(encoding="utf-8"))


def test_textmate_files_are_current() -> None:
    for name, data in rendered().items():
        assert (TEXTMATE / name).read_bytes() == data, "run python -m marionette_lang.highlight.textmate"
    assert plistlib.loads((TEXTMATE / PLIST_NAME).read_bytes()) == _grammar()


def _regexes(node: object) -> list[str]:
    if isinstance(node, dict):
        return [v for k, v in node.items() if k in ("match", "begin", "end")] + [
            r for v in node.values() for r in _regexes(v)]
    return [r for v in node for r in _regexes(v)] if isinstance(node, list) else []


def test_textmate_regexes_compile_in_python() -> None:
    regexes = _regexes(_grammar())
    assert len(regexes) > 20
    for regex in regexes:
        re.compile(regex)


def tm_scopes(grammar: dict, text: str) -> list[str | None]:
    """The innermost scope of each character, by TextMate's rules: at each step the leftmost
    match of the current block's patterns wins, its end pattern first on a tie."""
    def flat(patterns: list[dict]) -> list[dict]:
        return [q for p in patterns for q in (flat(grammar["repository"][p["include"][1:]]["patterns"])
                                             if "include" in p else [p])]

    out: list[str | None] = [None] * len(text)
    stack: list[tuple[list[dict], dict | None]] = [(flat(grammar["patterns"]), None)]
    offset = 0
    for line in text.split("\n"):
        pos = 0
        while pos <= len(line):
            patterns, block = stack[-1]
            found = [(m, p) for p in ([block] if block else []) + patterns
                     if (m := re.compile(p["end"] if p is block else p.get("match", p.get("begin"))).search(line, pos))]
            if not found:
                break
            m, p = min(found, key=lambda f: f[0].start())  # min keeps the first of equals
            captures = p["endCaptures"] if p is block else p.get("captures", p.get("beginCaptures", {}))
            for group, cap in captures.items():
                if m.start(int(group)) >= 0:
                    out[offset + m.start(int(group)):offset + m.end(int(group))] = [cap["name"]] * len(m[int(group)])
            if p is block:
                stack.pop()
            elif "begin" in p:
                stack.append((flat(p["patterns"]), p))
            pos = max(m.end(), pos + 1)
        offset += len(line) + 1
    return out


@pytest.mark.parametrize("word", sorted(grammar_keywords()))
def test_textmate_scopes_every_keyword(word: str) -> None:
    assert tm_scopes(_grammar(), word) == [scope(keyword_kind(word))] * len(word)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", sorted(PARSEABLE))
def test_textmate_agrees_with_pygments(name: str) -> None:
    text = PARSEABLE[name]
    mine: list[str | None] = [None] * len(text)
    for i, t, v in lex(text):
        mine[i:i + len(v)] = [scope(t)] * len(v)
    theirs = tm_scopes(_grammar(), text)
    diff = [(text.count("\n", 0, i) + 1, text[i], mine[i], theirs[i]) for i in range(len(text))
            if not text[i].isspace() and mine[i] != theirs[i]]
    assert diff[:5] == []


def test_vscode_manifest_points_at_the_grammar() -> None:
    manifest = json.loads((TEXTMATE / "package.json").read_text(encoding="utf-8"))
    grammar = manifest["contributes"]["grammars"][0]
    assert (TEXTMATE / grammar["path"]).resolve() == TEXTMATE / JSON_NAME
    assert grammar["scopeName"] == _grammar()["scopeName"] == "source.marionette"
    language = manifest["contributes"]["languages"][0]
    assert language["extensions"] == [".mar"] and (TEXTMATE / language["configuration"]).is_file()
    config = json.loads((TEXTMATE / language["configuration"]).read_text(encoding="utf-8"))
    assert config["comments"]["lineComment"] == "#"
