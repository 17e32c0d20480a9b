"""Property test: mutated sources never crash the compiler (issue 2, acceptance).

The example sources and std.human are mutated (characters and whole tokens inserted,
deleted, replaced, duplicated, swapped) and compiled in-process. Every run must either
compile to a program whose numbers are all finite, or report errors that are all
located (`path:line:col: error[E...]`, with the source line and a caret under it). Any
exception escaping `compile_path` or `Diagnostics.render` fails the test. (The only unlocated
errors are about the command line, E050/E060/E061, or a top-level file that cannot be read;
the in-process compile of a file that exists produces none of them, so none is allowed here.)

The runs are derandomized so CI sees the same 2,400 inputs every time.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = {p.name: p.read_text(encoding="utf-8") for p in sorted((ROOT / "examples").glob("*.mar"))}
HUMAN_EXAMPLES = sorted(n for n, text in EXAMPLES.items() if "use std.human" in text)  # the ones hosting std.human
HUMAN = (ROOT / "marionette_lang" / "std" / "human.mar").read_text(encoding="utf-8")

# The lexical pieces of a `.mar` file, close to the grammar's terminals, so that token
# mutations remove or repeat whole words, numbers with units, strings and comments.
TOKEN = re.compile(r'"[^"\n]*"|#[^\n]*|[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?(?:[A-Za-z%]+(?:/[A-Za-z]+)?)?'
                   r"|[A-Za-z_][A-Za-z0-9_]*|\.\.|\r?\n|[ \t]+|.", re.S)


def tokenize(text: str) -> list[str]:
    out = TOKEN.findall(text)
    assert "".join(out) == text
    return out


KEYWORDS = ["marionette", "use", "class", "species", "segment", "root", "parent", "length", "radius", "rest",
            "at", "limit", "lock", "unless", "stature", "scale", "default", "pose", "for", "script", "fps", "key",
            "then", "scene", "frames", "figure", "facing", "play", "from", "camera", "globe", "look", "lon", "lat",
            "x", "y", "z", "std", "human", "female_50", "male_50", "rest"]
ODD = ["{", "}", ";", ":", ".", "..", ">", '"', "#", "\n", "\\\n", "\t", "\r\n", "\f", " ", "std.human",
       "std.nope", '"missing.mar"', '"host.mar"', '"human.mar"', '"case.mar"', '"/"', '""', "0", "-1", "12",
       "0.5", "1e999deg", "-1e999m", "1e-320", "1e-320fps", "1e308m", "99999999999999", "1e12", "-0deg", "360deg",
       "1e400", "nan", "inf", "10furlongs", "5m/s", "30Hz", "2ms", "1%", "é", "\u00a0", "\u2028", "\x00", "\ufeff",
       "Root", "_", "a" * 300, "\udcff"]  # a lone surrogate is written as the invalid UTF-8 byte 0xff
NUMBER = re.compile(r"[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?(?P<unit>(?:[A-Za-z%]+(?:/[A-Za-z]+)?)?)")
EXTREME = ["0", "-0", "0.0", "1e999", "-1e999", "1e308", "-1e308", "1e-320", "99999999999999", "1e12", "-1",
           "360", "-360", "4e9", "0.000001"]
SOURCE_TOKENS = sorted({t for src in [*EXAMPLES.values(), HUMAN] for t in tokenize(src)})
VOCAB = sorted(set(KEYWORDS + ODD + SOURCE_TOKENS))
NAME = re.compile(r"[a-z_][a-z0-9_]*")
# Names that are not keywords (segments, poses, scripts, bodies): swapping them keeps the syntax.
IDENTS = (re.compile(f"(?!(?:{'|'.join(KEYWORDS)})$){NAME.pattern}"),
          sorted({t for t in SOURCE_TOKENS if NAME.fullmatch(t)} - set(KEYWORDS) | {"nope", "rex", "_", "root"}))
# Token edits, weighted toward those that keep the syntax (so the checks behind the parser run too).
TOKEN_OPS = ["insert", "delete", "replace", "duplicate", "swap", "name", "name", "name", "number", "number",
             "extreme", "extreme", "line_delete", "line_duplicate", "line_swap"]
NUMBERS = (NUMBER, sorted({t for t in ODD + SOURCE_TOKENS if NUMBER.fullmatch(t)}))

# Characters that matter to the lexer, and some that break lines for Python but not for it.
chars = st.one_of(st.sampled_from("{}();:.#\"\\\n\t 0123456789-+.eExyzmcdgsrad/A_é\r\f\v\x00\x85\xa0\u2028\u2029"),
                  st.characters(blacklist_categories=("Cs",)))


def _char_edit(draw: st.DrawFn, text: str) -> str:
    n = len(text)
    i = draw(st.integers(0, n))
    op = draw(st.sampled_from(["insert", "delete", "replace"]))
    if op == "insert":
        return text[:i] + draw(st.text(chars, min_size=1, max_size=3)) + text[i:]
    if not n:
        return text
    j = min(n, i + draw(st.integers(1, 3)))
    i = min(i, n - 1)
    return text[:i] + ("" if op == "delete" else draw(st.text(chars, min_size=1, max_size=3))) + text[j:]


def _token_edit(draw: st.DrawFn, text: str) -> str:
    toks = tokenize(text)
    words = [k for k, t in enumerate(toks) if not t.isspace()] or [0]
    i = draw(st.sampled_from(words))
    op = draw(st.sampled_from(TOKEN_OPS))
    if op.startswith("line"):
        return _line_edit(draw, text, op)
    if not toks or op == "insert":
        toks.insert(i, draw(st.sampled_from(VOCAB)))
    elif op == "delete":
        del toks[i : i + draw(st.integers(1, 3))]
    elif op == "replace":
        toks[i] = draw(st.sampled_from(VOCAB))
    elif op == "duplicate":
        toks.insert(i, toks[i] + " ")
    elif op == "swap":
        j = draw(st.sampled_from(words))
        toks[i], toks[j] = toks[j], toks[i]
    else:  # a token for one of its own kind, which mostly keeps the syntax and tests the checks
        kinds = {"name": IDENTS, "number": NUMBERS, "extreme": NUMBERS}[op]
        same = [k for k in words if kinds[0].fullmatch(toks[k])]
        if same:
            k = draw(st.sampled_from(same))
            if op == "extreme":  # overflow, underflow and zero, with the unit kept
                toks[k] = draw(st.sampled_from(EXTREME)) + NUMBER.fullmatch(toks[k])["unit"]
            else:
                toks[k] = draw(st.sampled_from(kinds[1]))
    return "".join(toks)


def _line_edit(draw: st.DrawFn, text: str, op: str) -> str:
    """Whole statements deleted, repeated or swapped: duplicates, cycles, dangling names."""
    lines = text.split("\n")
    i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
    if op == "line_delete":
        del lines[i]
    elif op == "line_duplicate":
        lines.insert(j, lines[i])
    else:
        lines[i], lines[j] = lines[j], lines[i]
    return "\n".join(lines)


@st.composite
def mutated(draw: st.DrawFn, text: str) -> str:
    """`text` with one to four edits, a third of them of characters, the rest of whole tokens."""
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 2, 3, 4]))):  # mostly one edit, so the checks behind
        text = _char_edit(draw, text) if draw(st.integers(0, 2)) == 0 else _token_edit(draw, text)  # the parser run
    return text


LOCATED = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): error\[E\d{3}\]: \S")
WARNING = re.compile(r"^(?:.+?:\d+:\d+: )?warning\[W\d{3}\]: \S")


def write(path: Path, text: str) -> None:
    path.write_bytes(text.encode("utf-8", "surrogateescape"))


def finite_numbers(value: object, where: str = "program") -> list[str]:
    """Paths to every non-finite float inside an IR value (empty when all are finite)."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [where]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [bad for f in dataclasses.fields(value)
                for bad in finite_numbers(getattr(value, f.name), f"{where}.{f.name}")]
    if isinstance(value, tuple | list):
        return [bad for i, v in enumerate(value) for bad in finite_numbers(v, f"{where}[{i}]")]
    return []


def check(entry: Path, clamp: bool = False) -> None:
    """Compile `entry`; it compiles cleanly, or every error is located and renders with a caret."""
    diags = Diagnostics()
    program = compile_path(entry, diags, clamp=clamp)
    rendered = [diags.render(d) for d in diags.items]
    assert (program is None) == diags.has_errors, rendered
    if program is not None:
        bad = finite_numbers(program)
        assert not bad, f"non-finite numbers compiled: {bad[:5]}"
        return
    for diag, text in zip(diags.items, rendered, strict=True):
        lines = text.split("\n")
        if diag.severity == "warning":
            assert WARNING.match(lines[0]), text
            continue
        head = LOCATED.match(lines[0])
        assert head is not None, f"unlocated error:\n{text}"
        assert diag.span is not None and head["path"] == diag.span.path
        source = diags.sources.get(diag.span.path)
        assert source is not None, f"no source kept for {diag.span.path}"
        src_lines = [ln.removesuffix("\r") for ln in source.split("\n")]  # lines as the lexer counts them
        line, col = int(head["line"]), int(head["col"])
        assert 1 <= line <= max(1, len(src_lines)), text
        if src_lines:
            shown = src_lines[line - 1].expandtabs(1)
            assert 1 <= col <= len(shown) + 1, text
            assert lines[1].endswith(shown) and "|" in lines[1], text
            caret = lines[2]
            assert caret.strip() and set(caret.strip()) == {"^"}, text
            assert caret.index("^") == lines[1].index("|") + 2 + col - 1, text


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


FUZZ = dict(deadline=None, derandomize=True, database=None, print_blob=True,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@settings(max_examples=1600, **FUZZ)
@given(data=st.data(), name=st.sampled_from(sorted(EXAMPLES)), clamp=st.booleans())
def test_mutated_examples_never_crash(workdir: Path, data: st.DataObject, name: str, clamp: bool) -> None:
    entry = workdir / "case.mar"
    write(entry, data.draw(mutated(EXAMPLES[name]), label="source"))
    check(entry, clamp)


@settings(max_examples=800, **FUZZ)
@given(data=st.data(), name=st.sampled_from(HUMAN_EXAMPLES), clamp=st.booleans())
def test_mutated_std_human_never_crashes(workdir: Path, data: st.DataObject, name: str, clamp: bool) -> None:
    """A mutated copy of std.human, `use`d by path from an unmutated example."""
    write(workdir / "human.mar", data.draw(mutated(HUMAN), label="human.mar"))
    host = workdir / "host.mar"
    host.write_text(hosted(EXAMPLES[name]), encoding="utf-8")
    check(host, clamp)


def hosted(example: str) -> str:
    """An example that uses `human.mar` beside it instead of the library's std.human."""
    assert "use std.human" in example
    return example.replace("use std.human", 'use "human.mar"')


def test_unmutated_sources_compile(tmp_path: Path) -> None:
    """The control: unmutated, every example compiles, also with std.human used by path."""
    assert EXAMPLES, "no examples found"
    for text in [*EXAMPLES.values(), HUMAN]:
        assert "".join(tokenize(text)) == text
    (tmp_path / "human.mar").write_text(HUMAN, encoding="utf-8")
    for name, text in EXAMPLES.items():
        assert compile_path(ROOT / "examples" / name, Diagnostics()) is not None
        if name not in HUMAN_EXAMPLES:
            continue
        (tmp_path / name).write_text(hosted(text), encoding="utf-8")
        diags = Diagnostics()
        assert compile_path(tmp_path / name, diags) is not None, [diags.render(d) for d in diags.items]
