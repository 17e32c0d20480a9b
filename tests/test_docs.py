"""The reference pages checked against the grammar and the compiler (issue 6, item 5).

docs/language.md: every grammar rule is shown by an example that parses
---------------------------------------------------------------------------
Every fenced block of the page has an info string. Blocks marked ```marionette are parsed with the
project's parser; each must parse. A block is a whole file, unless its info string says where it
stands: ```marionette inside=KIND wraps it in the smallest file that gives it a place (WRAPPERS
below: `inside=scene` puts it in a `scene`, `inside=figure` in a figure of a scene).
Only what the block itself holds counts: tree nodes and tokens that start on the wrapper's lines
do not.

Which rules count: every rule of marionette.lark that can be a node of a parse tree, that is every
named rule (`class_decl`, `axis_value`, ...). Rules written with a leading `_` (`_top`, `_ref`,
`_seg_attr`, `_body_items`, ...) are inlined by lark and never appear as nodes; the grammar has no
`?rule`s (grammar/__init__.py refuses them). An inlined rule is a choice among named rules and
terminals, so its alternatives are covered by asking, besides the named rules, for every terminal a
tree keeps (NAME, QNAME, NUMBER, STRING, AXIS, GLOBE_KEY, HOLD): `_ref`'s QNAME alternative (a
module's name) and `ease`'s HOLD need examples of their own. Anonymous keywords (`"class"`) are
dropped from trees, and `_SEP` and COMMENT never reach them. Both sets are read from the parser.

docs/errors.md: every code, a failing example and its fix
-------------------------------------------------------------
The codes the compiler and the commands can emit are read from the source (`emitted_codes`): the
string literals that are a whole code (`diags.error("E030", ...)`, `Diagnostic("error", "E107",
...)`, `C3dError("E115", ...)`), codes printed directly (`f"error[E068]: ..."`), and codes built
from a prefix and a number (`"E0" + code` with `code, ... = "47", ...` in the same function).
Docstrings are not read; a literal that looks like part of a code but is used in any other way
fails the test, so a code cannot be emitted without this test seeing it.

The page has one entry per code: a `### CODE ...` heading, then what the code means, then blocks
whose info string is `LANG fails` (the failing example) or `LANG fixed` (the fix). Each set of
blocks makes files and commands:

- A block's text is split into files at lines `# file: PATH`; text before the first such line is
  `main.mar` (so a plain ```marionette fails block is the file `main.mar`). A block of another
  language (toml, bvh, python, json) starts with its `# file:` line. The `# file:` lines are not
  written into the files.
- ```sh blocks hold the commands, one per `$ ` line: `marionette ...` runs the command line in
  this process (`marionette_lang.cli.main`), `python FILE ...` runs the venv's Python, anything
  else (`mkdir`, `ln`) runs as a program, all in the example's folder. Without an sh block the
  command is `marionette check main.mar`.
- The fix starts from the failing example's files and commands: its blocks replace the files they
  name and, when it has an sh block, the commands. A ```diff fixed block changes a file instead of
  replacing it: after its `# file: PATH` line, lines starting with ` ` (kept), `-` (removed) and
  `+` (added), hunks separated by `@@` lines; each hunk's kept and removed lines must appear, in
  order and together, in the file.
- Blocks marked `shared` (the page's last section) are files written into every example's folder.

The failing example must print the code (`error[CODE]` for E, `warning[CODE]` for W). The fix must
not print it, and must succeed: every command exits 0 and no error is printed at all.

Codes with no example are listed in NO_EXAMPLE with the reason; their entries must still exist.
"""

from __future__ import annotations

import ast
import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from lark import Token

from marionette_lang.cli import main
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.grammar import parse, parser

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "marionette_lang"
LANGUAGE = ROOT / "docs" / "language.md"
ERRORS = ROOT / "docs" / "errors.md"

# Codes with no example in docs/errors.md, each with the reason. Keep this list short.
NO_EXAMPLE = {
    # `marionette lsp` reports an exception raised inside the compiler as E000 rather than dying:
    # only a bug in marionette_lang produces it, and a documented example of a bug would be fixed.
    "E000": "an internal error of the compiler, reported by the language server",
    # A disk with less free space than the file's bound: a tmpfs mounted for the purpose, which
    # tests/test_budgets.py::test_a_full_disk_is_refused_before_the_work does as root.
    "E075": "needs a nearly full disk; tested on a small tmpfs in tests/test_budgets.py",
}

# ```marionette inside=KIND: the text before and after the block (whole lines).
WRAPPERS = {
    "scene": ("scene s {", "}"),
    "figure": ("scene s {\n  figure f : c {", "  }\n}"),
}


# --- fenced blocks ------------------------------------------------------------------------------------

@dataclass
class Block:
    info: list[str]  # the info string's words: language, then the rest
    text: str
    line: int  # the line of the opening fence, 1-based
    heading: str  # the nearest heading above it

    @property
    def lang(self) -> str:
        return self.info[0] if self.info else ""


FENCE = re.compile(r"^(?P<indent>\s*)```(?P<info>.*)$")
HEADING = re.compile(r"^#{1,6} (?P<title>.*)$")


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of a Markdown page, each dedented by its fence's indentation."""
    out: list[Block] = []
    lines = path.read_text(encoding="utf-8").split("\n")
    heading, i = "", 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if m is None:
            h = HEADING.match(lines[i])
            if h:
                heading = h["title"]
            i += 1
            continue
        indent, start, body = len(m["indent"]), i, []
        i += 1
        while i < len(lines) and lines[i].strip() != "```":
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i])
            i += 1
        assert i < len(lines), f"{path.name}:{start + 1}: the block is never closed"
        out.append(Block(m["info"].split(), "\n".join(body) + "\n", start + 1, heading))
        i += 1
    return out


# --- docs/language.md ---------------------------------------------------------------------------------

def grammar_names() -> tuple[set[str], set[str]]:
    """The named rules (tree nodes) and the terminals a tree keeps, read from the parser."""
    rules = parser().rules
    named = {str(r.origin.name) for r in rules if not str(r.origin.name).startswith("_")}
    kept = {sym.name for r in rules for sym in r.expansion
            if sym.is_term and not sym.filter_out and not sym.name.startswith("_")}
    return named, kept


def shown(block: Block) -> tuple[set[str], set[str]]:
    """Parse a ```marionette block of language.md (wrapped when it says `inside=`): the rule names
    and token types of what the block itself holds."""
    options = dict(word.split("=", 1) for word in block.info[1:] if "=" in word)
    assert set(options) <= {"inside"} and len(options) == len(block.info) - 1, \
        f"language.md:{block.line}: unknown option in ```{' '.join(block.info)}"
    before, after = WRAPPERS[options["inside"]] if "inside" in options else ("", "")
    skip = before.count("\n") + 1 if before else 0
    text = (before + "\n" if before else "") + block.text + (after + "\n" if after else "")
    diags = Diagnostics(sources={"language.md": text})
    parsed = parse(text, "language.md", diags)
    assert parsed is not None, f"language.md:{block.line}: the example does not parse:\n" + \
        "\n".join(diags.render(d) for d in diags.items)
    last = skip + block.text.count("\n")
    rules = {t.data for t in parsed.tree.iter_subtrees() if skip < t.meta.line <= last}
    tokens = {t.type for t in parsed.tree.scan_values(lambda v: isinstance(v, Token)) if skip < t.line <= last}
    return rules, tokens


def test_language_blocks_say_their_language() -> None:
    for block in blocks(LANGUAGE):
        assert block.lang, f"language.md:{block.line}: a block without a language (```marionette, ```sh, ...)"


def test_every_grammar_rule_is_shown_in_language_md() -> None:
    named, kept = grammar_names()
    assert {"class_decl", "axis_value", "start"} <= named and {"NAME", "QNAME", "HOLD"} <= kept
    rules: set[str] = set()
    tokens: set[str] = set()
    examples = [b for b in blocks(LANGUAGE) if b.lang == "marionette"]
    assert len(examples) >= 10
    for block in examples:
        r, t = shown(block)
        rules |= r
        tokens |= t
    assert named - rules == set(), f"grammar rules with no example in docs/language.md: {sorted(named - rules)}"
    assert kept - tokens == set(), f"terminals with no example in docs/language.md: {sorted(kept - tokens)}"


# --- the codes the source can emit --------------------------------------------------------------------

CODE = re.compile(r"[EW]\d{3}")
PRINTED = re.compile(r"(?:error|warning)\[([EW]\d{3})\]")
PREFIX = re.compile(r"[EW]\d{0,2}")


def _docstrings(tree: ast.AST) -> set[int]:
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _digits_bound_to(scope: ast.AST, name: str) -> set[str]:
    """The digit strings a name is assigned in a function, directly or in a tuple assignment."""
    found: set[str] = set()
    for node in ast.walk(scope):
        if not isinstance(node, ast.Assign):
            continue
        for target in node.targets:
            pairs = []
            if isinstance(target, ast.Name):
                pairs = [(target, node.value)]
            elif isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple):
                pairs = list(zip(target.elts, node.value.elts, strict=False))
            for t, v in pairs:
                if isinstance(t, ast.Name) and t.id == name and isinstance(v, ast.Constant) \
                        and isinstance(v.value, str) and v.value.isdigit():
                    found.add(v.value)
    return found


def emitted_codes() -> dict[str, set[str]]:
    """code -> the source files (relative) that emit it."""
    codes: dict[str, set[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = str(path.relative_to(ROOT))
        tree = ast.parse(path.read_text(encoding="utf-8"), rel)
        skip = _docstrings(tree)
        used: set[int] = set()
        for fn in ast.walk(tree):  # "E0" + code, code being assigned "47" and "48" in the same function
            if not isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Add) \
                        and isinstance(node.left, ast.Constant) and isinstance(node.left.value, str) \
                        and PREFIX.fullmatch(node.left.value) and isinstance(node.right, ast.Name):
                    digits = _digits_bound_to(fn, node.right.id)
                    assert digits, f"{rel}:{node.lineno}: a code built from `{node.right.id}`, whose values " \
                                   "this test cannot find"
                    for d in digits:
                        code = node.left.value + d
                        assert CODE.fullmatch(code), f"{rel}:{node.lineno}: `{code}` is not a code"
                        codes.setdefault(code, set()).add(rel)
                    used.add(id(node.left))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Constant) or not isinstance(node.value, str) or id(node) in skip:
                continue
            if CODE.fullmatch(node.value):
                codes.setdefault(node.value, set()).add(rel)
            elif PREFIX.fullmatch(node.value) and node.value not in ("E", "W") and id(node) not in used:
                raise AssertionError(f"{rel}:{node.lineno}: `{node.value}` looks like part of a code, "
                                     "built in a way this test cannot read")
            for code in PRINTED.findall(node.value):
                codes.setdefault(code, set()).add(rel)
    return codes


def test_the_code_reader_finds_every_kind_of_emission() -> None:
    codes = emitted_codes()
    assert {"E030", "W001", "E107", "E115", "E068", "E047", "W048", "E126"} <= set(codes)
    assert "marionette_lang/compiler/scripts.py" in codes["W047"]
    assert all(CODE.fullmatch(c) for c in codes)


# --- docs/errors.md -----------------------------------------------------------------------------------

ENTRY = re.compile(r"^(?P<code>[EW]\d{3})\b")
FILE_MARK = re.compile(r"^# file: (?P<path>\S+)\s*$")
ROLES = ("fails", "fixed", "shared")


@dataclass
class Example:
    files: dict[str, str] = field(default_factory=dict)
    commands: list[str] = field(default_factory=list)
    patches: list[tuple[str, list[str], int]] = field(default_factory=list)  # path, hunk, errors.md line


@dataclass
class Entry:
    code: str
    line: int
    fails: Example | None = None
    fixed: Example | None = None


def split_files(block: Block) -> dict[str, str]:
    files: dict[str, list[str]] = {}
    current = "main.mar" if block.lang == "marionette" else None
    for line in block.text.removesuffix("\n").split("\n"):
        m = FILE_MARK.match(line)
        if m:
            current = m["path"]
            assert not Path(current).is_absolute() and ".." not in Path(current).parts, \
                f"errors.md:{block.line}: `{current}` leaves the example's folder"
            files.setdefault(current, [])
            continue
        assert current is not None, f"errors.md:{block.line}: a ```{block.lang} block starts with `# file: PATH`"
        files.setdefault(current, []).append(line)
    return {name: "\n".join(lines).strip("\n") + "\n" for name, lines in files.items()}


def patches(block: Block) -> list[tuple[str, list[str], int]]:
    lines = block.text.removesuffix("\n").split("\n")
    m = FILE_MARK.match(lines[0])
    assert m, f"errors.md:{block.line}: a ```diff block starts with `# file: PATH`"
    hunks: list[list[str]] = [[]]
    for line in lines[1:]:
        if line.startswith("@@"):
            hunks.append([])
        else:
            assert line[:1] in (" ", "-", "+") or line == "", f"errors.md:{block.line}: `{line}` in a diff"
            hunks[-1].append(line)
    return [(m["path"], hunk, block.line) for hunk in hunks if hunk]


def patched(files: dict[str, str], changes: list[tuple[str, list[str], int]]) -> dict[str, str]:
    """The files with each hunk applied: its kept and removed lines replaced by its kept and added ones."""
    out = dict(files)
    for path, hunk, line in changes:
        assert path in out, f"errors.md:{line}: the diff changes `{path}`, which the example does not have"
        old = [ln[1:] for ln in hunk if ln[:1] in (" ", "-") or ln == ""]
        new = [ln[1:] for ln in hunk if ln[:1] in (" ", "+") or ln == ""]
        text = out[path].split("\n")
        at = next((i for i in range(len(text) - len(old) + 1) if text[i:i + len(old)] == old), None)
        assert at is not None, f"errors.md:{line}: the diff's lines are not in `{path}`:\n" + "\n".join(old)
        out[path] = "\n".join(text[:at] + new + text[at + len(old):])
    return out


def read_errors() -> tuple[dict[str, Entry], dict[str, str]]:
    """The entries of errors.md by code, and the shared files."""
    entries: dict[str, Entry] = {}
    shared: dict[str, str] = {}
    text = ERRORS.read_text(encoding="utf-8").split("\n")
    for n, line in enumerate(text, 1):
        if line.startswith("### "):
            m = ENTRY.match(line[4:])
            assert m, f"errors.md:{n}: a `###` heading is an entry and starts with its code"
            assert m["code"] not in entries, f"errors.md:{n}: a second entry for {m['code']}"
            entries[m["code"]] = Entry(m["code"], n)
    for block in blocks(ERRORS):
        roles = [w for w in block.info[1:] if w in ROLES]
        assert len(roles) == 1 and len(block.info) == 2, \
            f"errors.md:{block.line}: an example block is ```LANG fails, ```LANG fixed or ```LANG shared"
        role = roles[0]
        if role == "shared":
            assert block.lang != "sh", f"errors.md:{block.line}: shared blocks are files"
            shared.update(split_files(block))
            continue
        m = ENTRY.match(block.heading)
        assert m, f"errors.md:{block.line}: an example outside an entry (under `{block.heading}`)"
        entry = entries[m["code"]]
        example = getattr(entry, role) or Example()
        setattr(entry, role, example)
        if block.lang == "sh":
            lines = [ln for ln in block.text.split("\n") if ln.strip()]
            assert all(ln.startswith("$ ") for ln in lines), f"errors.md:{block.line}: commands start with `$ `"
            example.commands += [ln[2:] for ln in lines]
        elif block.lang == "diff":
            assert role == "fixed", f"errors.md:{block.line}: only a fix is a diff"
            example.patches += patches(block)
        else:
            example.files.update(split_files(block))
    return entries, shared


ENTRIES, SHARED = read_errors()
EXAMPLES = sorted(c for c, e in ENTRIES.items() if c not in NO_EXAMPLE)


def test_every_emitted_code_has_an_entry() -> None:
    codes = emitted_codes()
    missing = {c: sorted(f) for c, f in codes.items() if c not in ENTRIES}
    assert not missing, f"codes with no `### CODE` entry in docs/errors.md: {missing}"
    stale = sorted(set(ENTRIES) - set(codes))
    assert not stale, f"docs/errors.md documents codes nothing emits: {stale}"


def test_no_example_list_is_honest() -> None:
    for code in NO_EXAMPLE:
        assert code in ENTRIES, f"{code} is allow-listed but has no entry"
        assert ENTRIES[code].fails is None and ENTRIES[code].fixed is None, f"{code} has an example after all"
    for code in EXAMPLES:
        assert ENTRIES[code].fails is not None, f"docs/errors.md: {code} has no failing example (```LANG fails)"
        assert ENTRIES[code].fixed is not None, f"docs/errors.md: {code} has no fix (```LANG fixed)"


def run_command(command: str, folder: Path) -> tuple[int, str]:
    """One `$` line in `folder`: its exit status and everything it printed."""
    argv = shlex.split(command)
    if argv[0] == "marionette":
        out, err = io.StringIO(), io.StringIO()
        with contextlib.chdir(folder), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main(argv[1:])
        return status, out.getvalue() + err.getvalue()
    if argv[0] == "python":
        argv[0] = sys.executable
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.run(argv, cwd=folder, capture_output=True, text=True, timeout=300, env=env, check=False)
    return proc.returncode, proc.stdout + proc.stderr


def run_example(files: dict[str, str], commands: list[str], folder: Path) -> list[tuple[str, int, str]]:
    folder.mkdir()
    for name, text in {**SHARED, **files}.items():
        target = folder / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(text, encoding="utf-8")
    return [(c, *run_command(c, folder)) for c in commands or ["marionette check main.mar"]]


def shown_runs(runs: list[tuple[str, int, str]]) -> str:
    return "\n".join(f"$ {c}  (exit {s})\n{out}" for c, s, out in runs)


@pytest.fixture
def quiet_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """The examples assume the defaults: no budget or cap from the environment."""
    for name in ("MARIONETTE_MEMORY_BUDGET", "MARIONETTE_MAX_POINTS"):
        monkeypatch.delenv(name, raising=False)


@pytest.mark.parametrize("code", EXAMPLES)
def test_error_example(code: str, tmp_path: Path, quiet_env: None) -> None:
    entry = ENTRIES[code]
    assert entry.fails is not None and entry.fixed is not None
    mark = f"{'error' if code[0] == 'E' else 'warning'}[{code}]"
    runs = run_example(entry.fails.files, entry.fails.commands, tmp_path / "fails")
    assert any(mark in out for _, _, out in runs), \
        f"errors.md:{entry.line}: the failing example of {code} does not print {mark}:\n{shown_runs(runs)}"
    assert "Traceback" not in shown_runs(runs), shown_runs(runs)
    files = patched({**entry.fails.files, **entry.fixed.files}, entry.fixed.patches)
    runs = run_example(files, entry.fixed.commands or entry.fails.commands, tmp_path / "fixed")
    printed = shown_runs(runs)
    assert f"[{code}]" not in printed, f"errors.md:{entry.line}: the fix of {code} still prints it:\n{printed}"
    assert all(status == 0 for _, status, _ in runs) and "error[" not in printed, \
        f"errors.md:{entry.line}: the fix of {code} does not succeed:\n{printed}"
