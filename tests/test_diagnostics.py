"""Bad input through the real CLI: exit status, located diagnostics, and no output (issue 2).

Each file in tests/fixtures/errors/ is one failing case. Its leading comment lines say what
the compiler must print:

    # expect: E030 5:24+5 unknown parent `tosro`     an error at line 5, column 24, 5 carets wide,
                                                     whose message contains the text after the location
    # expect: E011 include/cycle_c.mar:3:1 ...       an error located in another file (relative path)
    # expect: E050 - unknown scene `wav`              an error with no location (about the command line)
    # hint: did you mean `torso`?                     the previous error has a hint containing this text
    # args: --scene wav                               extra arguments to `marionette compile`
    # out: scene.txt                                  the output name (default out.usda)
    # clamp: W040 6:16+9 ...                          with --clamp the file compiles, with this warning

A fixture file must print exactly its expected errors (no more), each as
`path:line:col: error[E0xx]: message`, the source line, a caret run under the span and its
hint; the compile must exit 1, create no output file, leave an existing output file
untouched (bytes and mtime), and leave no temporary file behind.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from marionette_lang.cli import main

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "errors"
CASES = sorted(p.name for p in FIXTURES.glob("*.mar"))
SENTINEL = b"#usda 1.0\n# a sentinel: a failed compile must leave this file as it is\n"
OLD_TIME_NS = 1_000_000_000 * 10**9  # 2001-09-09: an mtime no compile could give the sentinel

DIRECTIVE = re.compile(r"^# (?P<kind>expect|hint|args|out|clamp): (?P<rest>.*)$")
EXPECT = re.compile(r"^(?P<code>[EW]\d{3}) (?:(?:(?P<file>[^\s:]+):)?(?P<line>\d+):(?P<col>\d+)(?:\+(?P<width>\d+))?|-)"
                    r" (?P<message>.+)$")
HEADER = re.compile(r"^(?:(?P<path>\S.*?):(?P<line>\d+):(?P<col>\d+): )?(?P<severity>error|warning)"
                    r"\[(?P<code>[EW]\d{3})\]: (?P<message>.*)$")


@dataclass
class Expect:
    code: str
    file: str | None  # relative to FIXTURES; None with line None means unlocated
    line: int | None
    col: int | None
    width: int | None
    message: str
    hints: list[str] = field(default_factory=list)


@dataclass
class Fixture:
    name: str
    expects: list[Expect] = field(default_factory=list)
    clamp: list[Expect] = field(default_factory=list)
    args: list[str] = field(default_factory=list)
    out: str = "out.usda"

    @property
    def lines(self) -> list[str]:
        return source_lines(self.name)


def source_lines(name: str) -> list[str]:
    """A fixture's lines as the compiler counts them (lines end at \\n; bad bytes shown as U+FFFD)."""
    return (FIXTURES / name).read_bytes().decode("utf-8", errors="replace").split("\n")


def _expect(text: str, name: str) -> Expect:
    m = EXPECT.match(text)
    assert m, f"{name}: malformed expectation {text!r}"
    located = m["line"] is not None
    return Expect(m["code"], (m["file"] or name) if located else None,
                  int(m["line"]) if located else None, int(m["col"]) if located else None,
                  int(m["width"]) if m["width"] else None, m["message"])


def read_fixture(name: str) -> Fixture:
    fixture = Fixture(name)
    last: Expect | None = None
    for line in source_lines(name):
        m = DIRECTIVE.match(line)
        if m is None:
            if line.startswith("#"):
                continue
            break
        kind, rest = m["kind"], m["rest"].strip()
        if kind in ("expect", "clamp"):
            last = _expect(rest, name)
            (fixture.expects if kind == "expect" else fixture.clamp).append(last)
        elif kind == "hint":
            assert last is not None, f"{name}: a hint must follow an expectation"
            last.hints.append(rest)
        elif kind == "args":
            fixture.args = rest.split()
        else:
            fixture.out = rest
    assert fixture.expects, f"{name}: no `# expect:` line"
    return fixture


@dataclass
class Block:
    """One printed diagnostic: its header match and the lines under it (source, carets, hint)."""

    head: re.Match[str]
    body: list[str]

    @property
    def hints(self) -> list[str]:
        return [ln.strip().removeprefix("hint:").strip() for ln in self.body if ln.strip().startswith("hint:")]


def blocks(stderr: str) -> list[Block]:
    out: list[Block] = []
    for line in stderr.split("\n"):
        m = HEADER.match(line)
        if m:
            out.append(Block(m, []))
        elif out and line:
            out[-1].body.append(line)
    return out


def matches(block: Block, want: Expect) -> bool:
    h = block.head
    if h["code"] != want.code or want.message not in h["message"]:
        return False
    if want.line is None:
        return h["path"] is None
    return (h["path"], h["line"], h["col"]) == (want.file, str(want.line), str(want.col))


def assert_rendered(block: Block, want: Expect, stderr: str) -> None:
    """The source line under the header, carets under the span, and the expected hints."""
    if want.line is not None:
        assert want.file is not None
        assert len(block.body) >= 2, f"no source line and caret for:\n{stderr}"
        gutter = f"{want.line:>4} | "
        source = source_lines(want.file)[want.line - 1].expandtabs(1)
        assert block.body[0] == gutter + source, f"wrong source line shown:\n{stderr}"
        caret = block.body[1]
        start = len(gutter) + want.col - 1
        assert caret[:start] == " " * start and caret[start:start + 1] == "^", f"caret not at col {want.col}:\n{stderr}"
        carets = len(caret) - start
        assert caret[start:] == "^" * carets, f"caret line malformed:\n{stderr}"
        if want.width is not None:
            assert carets == want.width, f"expected {want.width} carets, got {carets}:\n{stderr}"
        assert start + carets <= len(gutter) + max(len(source), want.col), f"carets run past the line:\n{stderr}"
    for hint in want.hints:
        assert any(hint in h for h in block.hints), f"missing hint {hint!r}:\n{stderr}"


def check_printed(fixture: Fixture, expects: list[Expect], stderr: str, severity: str) -> None:
    assert "Traceback" not in stderr and "internal error" not in stderr, stderr
    printed = [b for b in blocks(stderr) if b.head["severity"] == severity]
    for want in expects:
        found = [b for b in printed if matches(b, want)]
        assert found, f"{fixture.name}: no {want.code} at {want.file}:{want.line}:{want.col} " \
                      f"containing {want.message!r} in:\n{stderr}"
        assert_rendered(found[0], want, stderr)
    assert len(printed) == len(expects), f"{fixture.name}: expected {len(expects)} {severity}s:\n{stderr}"


def compile_(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    status = main(argv)
    return status, capsys.readouterr().err


@pytest.fixture(autouse=True)
def in_fixtures(monkeypatch: pytest.MonkeyPatch) -> None:
    """Run from the fixture folder, so diagnostics show paths relative to it."""
    monkeypatch.chdir(FIXTURES)


def folder_state(folder: Path) -> dict[str, tuple[bytes, int]]:
    return {p.name: (p.read_bytes() if p.is_file() else b"<dir>", p.stat().st_mtime_ns) for p in folder.iterdir()}


# Each case twice: with no output file yet, and with a sentinel at OUT that must survive (except
# where the output folder is missing on purpose, so there is nowhere to put one).
REJECTED = [(n, prior) for n in CASES for prior in ("absent", "sentinel")
            if prior == "absent" or "/" not in read_fixture(n).out]


@pytest.mark.parametrize(("name", "prior"), REJECTED)
def test_fixture_is_rejected(name: str, prior: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fixture = read_fixture(name)
    out = tmp_path / fixture.out
    if prior == "sentinel":
        out.write_bytes(SENTINEL)
        os.utime(out, ns=(OLD_TIME_NS, OLD_TIME_NS))
    before = folder_state(tmp_path)
    status, err = compile_(["compile", name, "-o", str(out), *fixture.args], capsys)
    assert status == 1, f"exit {status}:\n{err}"
    check_printed(fixture, fixture.expects, err, "error")
    assert folder_state(tmp_path) == before, "the output folder changed (output or temporary files written)"
    if prior == "absent":
        assert not out.exists()


CHECKABLE = [n for n in CASES
             if all(e.line is not None for e in read_fixture(n).expects) and "--scene" not in read_fixture(n).args]


@pytest.mark.parametrize("name", CHECKABLE)
def test_check_reports_the_same(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    """`marionette check` finds the same located errors and exits 1."""
    fixture = read_fixture(name)
    status, err = compile_(["check", name, *fixture.args], capsys)
    assert status == 1, err
    check_printed(fixture, fixture.expects, err, "error")


CLAMPED = [n for n in CASES if read_fixture(n).clamp]


def test_clamp_cases_exist() -> None:
    assert {"pose_out_of_limits.mar", "knee_lock.mar"} <= set(CLAMPED)


@pytest.mark.parametrize("name", CLAMPED)
def test_clamp_makes_it_a_warning(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fixture = read_fixture(name)
    out = tmp_path / "clamped.usda"
    status, err = compile_(["compile", name, "-o", str(out), "--clamp", *fixture.args], capsys)
    assert status == 0, err
    check_printed(fixture, fixture.clamp, err, "warning")
    assert not [b for b in blocks(err) if b.head["severity"] == "error"], err
    assert out.read_bytes().startswith(b"#usda 1.0")
    assert sorted(os.listdir(tmp_path)) == ["clamped.usda"], "temporary files left behind"
    status, err = compile_(["check", name, "--clamp"], capsys)
    assert status == 0, err


def test_several_errors_in_one_run(capsys: pytest.CaptureFixture[str]) -> None:
    """All of a file's errors come out of one run: six errors on six lines, from every stage."""
    status, err = compile_(["check", "several_errors.mar"], capsys)
    assert status == 1
    printed = [b.head for b in blocks(err) if b.head["severity"] == "error"]
    assert len({h["line"] for h in printed}) == 6, err
    assert {h["code"] for h in printed} == {"E020", "E021", "E022", "E030", "E040"}, err


def test_check_reports_every_file(capsys: pytest.CaptureFixture[str]) -> None:
    """`check A B` checks both files (exit 1 if either has errors)."""
    status, err = compile_(["check", "missing_unit.mar", "include/good_scene.mar", "unknown_parent.mar"], capsys)
    assert status == 1
    assert {b.head["path"] for b in blocks(err)} == {"missing_unit.mar", "unknown_parent.mar"}, err


def test_huge_scene_is_rejected_before_allocating(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """100 million frames x 27 joints is about 1 TiB: refused fast, with little memory used."""
    out = tmp_path / "huge.usda"
    tracemalloc.start()
    try:
        began = time.perf_counter()
        status, err = compile_(["compile", "memory_budget.mar", "-o", str(out)], capsys)
        elapsed = time.perf_counter() - began
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert status == 1 and "error[E052]" in err, err
    assert elapsed < 10, f"took {elapsed:.1f} s"
    assert peak < 64 * 1024**2, f"peak {peak / 1024**2:.0f} MiB allocated"
    assert not out.exists()


def test_memory_budget_is_configurable(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "small.usda"
    args = ["compile", "memory_budget_small.mar", "-o", str(out)]  # its `# args:` would set 100000
    status, err = compile_([*args, "--memory-budget", str(700 * 1024)], capsys)
    assert status == 1 and "5.58 MiB with its 20,000 cloud points over 1 figure," in err, err  # the cloud counts
    status, err = compile_([*args, "--memory-budget", str(6 * 1024**2)], capsys)
    assert status == 0 and out.exists(), err  # 632.81 KiB of arrays and 5 MiB of cloud fit in 6 MiB
    out.unlink()
    status, err = compile_(args, capsys)  # the default budget, 2 GiB
    assert status == 0 and out.exists(), err
    out.unlink()
    monkeypatch.setenv("MARIONETTE_MEMORY_BUDGET", "100000")
    status, err = compile_(args, capsys)
    assert status == 1 and "error[E052]" in err and "97.66 KiB" in err, err
    assert not out.exists()


@pytest.mark.parametrize("budget", ["0", "-5", "lots", "2.5"])
def test_memory_budget_must_be_a_positive_byte_count(budget: str, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    status, err = compile_(["compile", "memory_budget_small.mar", "-o", str(tmp_path / "x.usda"),
                            "--memory-budget", budget], capsys)
    assert status == 2, err
    assert "--memory-budget" in err
    assert not os.listdir(tmp_path)


def test_missing_source_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "x.usda"
    status, err = compile_(["compile", "no_such_file.mar", "-o", str(out)], capsys)
    assert status == 1
    assert "error[E010]: cannot read `no_such_file.mar`" in err, err
    assert not os.listdir(tmp_path)


def test_include_cycle_from_another_entry(capsys: pytest.CaptureFixture[str]) -> None:
    """Entering the same three-file cycle elsewhere names the chain from there."""
    status, err = compile_(["check", "include/cycle_b.mar"], capsys)
    assert status == 1
    assert ("include cycle: include/cycle_b.mar -> include/cycle_c.mar -> include_cycle.mar -> "
            "include/cycle_b.mar") in err, err


GOOD = "include/good_scene.mar"  # a valid scene: the control for the writer-failure tests


def _write_fails(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, Path]:
    out = tmp_path / name
    out.write_bytes(SENTINEL)
    os.utime(out, ns=(OLD_TIME_NS, OLD_TIME_NS))
    before = folder_state(tmp_path)
    status, err = compile_(["compile", GOOD, "-o", str(out)], capsys)
    assert folder_state(tmp_path) == before, "a failed write changed the output folder"
    return status, err, out


def test_failed_self_check_leaves_no_half_written_file(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A writer bug caught by the self-check is an internal error (3); OUT is untouched, no temporary."""
    from marionette_lang.usd import selfcheck

    def broken(*_args: object, **_kwargs: object) -> None:
        raise selfcheck.SelfCheckError("simulated writer bug")

    monkeypatch.setattr(selfcheck, "check_layer", broken)
    for name in ("scene.usda", "scene.usdc"):
        status, err, _ = _write_fails(name, tmp_path, capsys)
        assert status == 3 and "internal error" in err and "simulated writer bug" in err, err


def test_failed_rename_leaves_no_temporary(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_args: object) -> None:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(os, "replace", refuse)
    status, err, out = _write_fails("scene.usda", tmp_path, capsys)
    assert status == 1, err
    assert f"error[E061]: cannot write `{out}`: Permission denied" in err, err


def test_good_source_compiles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The control for the two tests above: the same compile succeeds when nothing fails."""
    out = tmp_path / "scene.usda"
    out.write_bytes(SENTINEL)
    status, err = compile_(["compile", GOOD, "-o", str(out)], capsys)
    assert status == 0, err
    assert out.read_bytes() != SENTINEL and sorted(os.listdir(tmp_path)) == ["scene.usda"]


def test_python_dash_m_entry_point(tmp_path: Path) -> None:
    """The real process: `python -m marionette_lang` exits 1 with every error located."""
    out = tmp_path / "out.usda"
    proc = subprocess.run([sys.executable, "-m", "marionette_lang", "compile", "several_errors.mar", "-o", str(out)],
                          cwd=FIXTURES, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 1, proc.stderr
    check_printed(read_fixture("several_errors.mar"), read_fixture("several_errors.mar").expects, proc.stderr,
                  "error")
    assert proc.stdout == ""
    assert not os.listdir(tmp_path)


DEEP = 3000  # well past Python's recursion limit, were names resolved by plain recursion


def _deep_sources() -> dict[str, str]:
    """Valid but extreme files: long chains of bases declared child first, and a long limb."""
    classes = [f"scene s {{\n  frames 0..1\n  figure f : c{DEEP - 1} {{ }}\n}}"]
    classes += [f"class c{i} : c{i - 1} {{ }}" for i in range(DEEP - 1, 0, -1)]
    classes.append("class c0 { segment head parent root length 20cm }")
    poses = ["use std.human", *(f"pose p{i} : p{i - 1} {{ }}" for i in range(DEEP - 1, 0, -1)),
             "pose p0 for human { left_arm x 10deg }",
             f"script s for human {{ key p{DEEP - 1} }}",
             "scene s {\n  frames 0..1\n  figure f : female_50 { play s from 0 }\n}"]
    limb = ["class snake {", "  segment s0 parent root length 1cm",
            *(f"  segment s{i} parent s{i - 1} length 1cm" for i in range(1, DEEP)), "}",
            "scene s {\n  frames 0..1\n  figure f : snake { }\n}"]
    return {"deep_classes.mar": "\n".join(classes), "deep_poses.mar": "\n".join(poses),
            "deep_limb.mar": "\n".join(limb)}


@pytest.mark.parametrize("name", sorted(_deep_sources()))
def test_deep_chains_compile(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """3,000 classes or poses each extending the next, or a 3,000-segment limb: no RecursionError."""
    source = tmp_path / name
    source.write_text(_deep_sources()[name] + "\n", encoding="utf-8")
    status, err = compile_(["compile", str(source), "-o", str(tmp_path / "deep.usda")], capsys)
    assert status == 0, err[-2000:]
    assert (tmp_path / "deep.usda").exists()


def test_output_that_is_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """OUT naming a folder: E061, exit 1, the folder untouched and no temporary left beside it."""
    (tmp_path / "scene.usda").mkdir()
    before = folder_state(tmp_path)
    status, err = compile_(["compile", GOOD, "-o", str(tmp_path / "scene.usda")], capsys)
    assert status == 1, err
    assert "error[E061]: cannot write" in err, err
    assert folder_state(tmp_path) == before and not os.listdir(tmp_path / "scene.usda")


def test_long_include_chain(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """1,500 files each using the next (and all using the last, a diamond): loaded once each."""
    n = 1500
    for i in range(1, n - 1):
        (tmp_path / f"f{i}.mar").write_text(f'use "f{i + 1}.mar"\nuse "f{n - 1}.mar"\n', encoding="utf-8")
    (tmp_path / f"f{n - 1}.mar").write_text("class c { segment a parent root length 1cm }\n", encoding="utf-8")
    (tmp_path / "f0.mar").write_text('use "f1.mar"\nscene s {\n  frames 0..1\n  figure f : c { }\n}\n',
                                     encoding="utf-8")
    status, err = compile_(["compile", str(tmp_path / "f0.mar"), "-o", str(tmp_path / "out.usda")], capsys)
    assert status == 0, err[-2000:]
    (tmp_path / f"f{n - 1}.mar").write_text('use "f0.mar"\n', encoding="utf-8")  # now the chain is a cycle
    status, err = compile_(["check", str(tmp_path / "f0.mar")], capsys)
    assert status == 1 and err.count("error[E011]: include cycle: ") == 1, err[-2000:]
