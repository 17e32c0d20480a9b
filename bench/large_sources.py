"""Row (13c): the issue's large sources end within 5 s: 100,000 keys, 100,000 flat segments,
10,000 cameras and a 1 MB line, through `check`, `fmt` and `compile` as a user runs them.

Each command is a fresh `marionette` process (start-up included), timed in the child's CPU
seconds (user + system, from `wait4`), which a neighbour's burst moves far less than wall-clock
time; wall-clock medians are reported beside them. The subject is the slowest command's median;
its baseline is the same command with `MARIONETTE_PARSER=lark`, lark's own lexing and parsing loop
in place of grammar/drive.py's, alternating with it round after round. Exit statuses are checked:
0 where the source is good (0 or 1 for `fmt --check`), 1 with E052 for 100,000 keys (more frames
than the memory budget).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from bench.timing import Row, Timing, fmt_s, work_dir

TARGET = 5.0
ROUNDS = 3
MARIONETTE = [sys.executable, "-m", "marionette_lang"]


def sources() -> dict[str, str]:
    keys = ("use std.human\nscript w for human {\n  fps 30\n" + "  key rest then 1\n" * 100_000
            + "  key rest\n}\nscene s {\n  fps 30\n  figure b : female_50 { play w from 0 }\n}\n")
    segments = ("class flat {\n" + "".join(f"  segment s{i} parent root length 1cm\n" for i in range(100_000))
                + "}\n\nscene s {\n  fps 30\n  frames 0..1\n  figure w : flat {}\n}\n")
    cameras = ("use std.human\n\nscene s {\n  fps 30\n  frames 0..1\n  figure b : female_50 {}\n"
               + "".join(f"  camera c{i} {{ globe lon {i % 360}deg lat 15deg radius 4m }}\n" for i in range(10_000))
               + "}\n")
    line = ("use std.human\n\n# " + "x" * (1 << 20)
            + "\nscene s {\n  fps 30\n  frames 0..1\n  figure b : female_50 {}\n}\n")
    return {"100,000 keys": keys, "100,000 segments": segments, "10,000 cameras": cameras, "a 1 MB line": line}


def _run(args: list[str], env: dict[str, str], status: int) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one command, whose exit status must be `status` (for
    `fmt --check`, -1: 0 or 1, as the file is or is not in the canonical layout)."""
    start = time.perf_counter()
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, code, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode() if proc.stderr else ""
    got = os.waitstatus_to_exitcode(code)
    if got != status and not (status == -1 and got in (0, 1)):
        raise AssertionError(f"{' '.join(args[3:])}: exit {got}, wanted {status}\n{err[:500]}")
    if status == 1 and "error[E052]" not in err:
        raise AssertionError(f"{' '.join(args[3:])}: no E052 in\n{err[:500]}")
    return usage.ru_utime + usage.ru_stime, wall


def run() -> Row:
    work = work_dir("large_sources")
    commands: dict[str, tuple[list[str], int]] = {}
    for name, text in sources().items():
        path = work / (name.replace(",", "").replace(" ", "_") + ".mar")
        path.write_text(text, encoding="utf-8")
        status = 1 if name == "100,000 keys" else 0
        commands[f"check {name}"] = ([*MARIONETTE, "check", str(path)], status)
        commands[f"fmt --check {name}"] = ([*MARIONETTE, "fmt", "--check", str(path)], -1)
        if status == 0:
            commands[f"compile {name}"] = ([*MARIONETTE, "compile", str(path), "-o", str(work / "out.usdc")], 0)
    fast = {**os.environ, "MARIONETTE_PARSER": "drive"}
    plain = {**os.environ, "MARIONETTE_PARSER": "lark"}
    cpu: dict[tuple[str, str], list[float]] = {}
    wall: dict[tuple[str, str], list[float]] = {}
    for _ in range(ROUNDS):
        for name, (args, status) in commands.items():
            for which, env in (("drive", fast), ("lark", plain)):
                c, w = _run(args, env, status)
                cpu.setdefault((name, which), []).append(c)
                wall.setdefault((name, which), []).append(w)
    timings = {key: Timing(tuple(v)) for key, v in cpu.items()}
    walls = {key: Timing(tuple(v)) for key, v in wall.items()}
    worst = max(commands, key=lambda n: timings[(n, "drive")].median)
    subject, baseline = timings[(worst, "drive")], timings[(worst, "lark")]
    details = [f"CPU seconds of each `marionette` process (user + system), {ROUNDS} rounds alternating the "
               "driver and `MARIONETTE_PARSER=lark`, medians; wall-clock medians beside them.",
               "Sources: " + ", ".join(f"{n} ({len(t) / 1e6:.1f} MB)" for n, t in sources().items()) + "."]
    for name in commands:
        d, b = timings[(name, "drive")], timings[(name, "lark")]
        dw, bw = walls[(name, "drive")].median, walls[(name, "lark")].median
        details.append(f"{name}: {fmt_s(d.median)} CPU, {fmt_s(dw)} wall; with lark's loop {fmt_s(b.median)} CPU, "
                       f"{fmt_s(bw)} wall ({b.median / d.median:.2f}x).")
    details.append(_phases(work / "100000_segments.mar"))
    details.append(_compile_phases(work / "100000_segments.mar", work / "phases.usdc"))
    return Row("13c", "large sources: check, fmt, compile", f"{worst} (the slowest)", f"{worst}, lark's loop",
               subject, baseline, "subject / baseline", subject.median / baseline.median,
               f"(subject <= {TARGET:g} s CPU)", subject.median <= TARGET, details)


def _phases(path: object) -> str:
    """Where `fmt` of 100,000 segments spends its CPU, stage by stage, in a fresh interpreter, beside
    the floor of any lexer written in Python: one `finditer` loop over the file's lexemes with the
    root lexer's own pattern, which does no parsing at all."""
    out = subprocess.run([sys.executable, "-m", "bench.large_sources", "--phases", str(path)], check=True,
                         capture_output=True, text=True).stdout.split()
    names = ["parse (tokens, states, tree)", "model", "layout", "render", "meaning check",
             "a bare regex loop over the lexemes"]
    parts = ", ".join(f"{n} {fmt_s(float(v))}" for n, v in zip(names, out, strict=True))
    return f"fmt of 100,000 segments in process, CPU by stage (interpreter start and imports aside): {parts}."


def _compile_phases(path: Path, out: Path) -> str:
    """Where `compile` of 100,000 segments spends its CPU, stage by stage, in a fresh interpreter:
    the imports, the front end, the arrays, and the USD layer's build, save and read-back."""
    got = subprocess.run([sys.executable, "-m", "bench.large_sources", "--compile-phases", str(path), str(out)],
                         check=True, capture_output=True, text=True).stdout.split()
    names = ["imports", "front end", "arrays", "layer build", "save", "self-check"]
    parts = ", ".join(f"{n} {fmt_s(float(v))}" for n, v in zip(names, got, strict=True))
    return f"compile of 100,000 segments in process, CPU by stage: {parts}."


def _compile_phase_times(path: str, out: str) -> list[float]:
    clock = time.process_time
    start = clock()
    from pxr import Sdf

    from marionette_lang.compiler import compile_path
    from marionette_lang.compiler.collector import paused
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.usd.selfcheck import check_layer
    from marionette_lang.usd.writer import build_layer, scene_arrays

    times = [clock() - start]
    start = clock()
    program = compile_path(path, Diagnostics())
    assert program is not None
    scene = program.scene(program.root_scenes[0])
    times.append(clock() - start)
    with paused():  # as write_scene runs
        start = clock()
        arrays = scene_arrays(scene)
        times.append(clock() - start)
        start = clock()
        layer = Sdf.Layer.CreateNew(out)
        build_layer(layer, scene, arrays)
        times.append(clock() - start)
        start = clock()
        layer.Save()
        del layer
        times.append(clock() - start)
        start = clock()
        check_layer(Path(out), scene, arrays)
        times.append(clock() - start)
    Path(out).unlink()
    return times


def _phase_times(path: str) -> list[float]:
    import gc

    from marionette_lang.format import _same_meaning
    from marionette_lang.format.align import render
    from marionette_lang.format.layout import Layout
    from marionette_lang.format.model import build, tokens_and_tree
    from marionette_lang.grammar import driver, parser

    text = Path(path).read_text(encoding="utf-8")
    driver()
    gc.disable()  # as format_source runs (compiler.collector.paused)
    clock, times = time.process_time, []
    start = clock()
    states: list[int] = []
    toks, tree = tokens_and_tree(None, text, states)
    times.append(clock() - start)
    start = clock()
    src = build(text, toks, tree)
    times.append(clock() - start)
    start = clock()
    lines = Layout(src).file()
    times.append(clock() - start)
    start = clock()
    out = render(lines)
    times.append(clock() - start)
    start = clock()
    _same_meaning(text, toks, tree, out, states)
    times.append(clock() - start)
    pattern = parser().parser.lexer.root_lexer.scanner._mres[0]
    start = clock()
    for m in pattern.finditer(text):
        m.lastgroup  # noqa: B018 - the least a lexer does with each lexeme
    times.append(clock() - start)
    return times


if __name__ == "__main__":  # one row alone: python -m bench.large_sources
    if sys.argv[1:2] == ["--phases"]:
        print(" ".join(f"{t:.4f}" for t in _phase_times(sys.argv[2])))
    elif sys.argv[1:2] == ["--compile-phases"]:
        print(" ".join(f"{t:.4f}" for t in _compile_phase_times(sys.argv[2], sys.argv[3])))
    else:
        print(run())
