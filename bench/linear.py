"""Row (13a): linear cost. 10x the source costs at most 12x the time for `check` and `fmt`.

Each kind of source is generated at two sizes, 1x and 10x: poses (many `pose` blocks, one line a
segment), keys (one script of many keys), segments (one class of many flat segments). For each
kind and each of check (`compile_path`, text to checked IR) and fmt (`format_source`, with its
meaning check), the 1x and the 10x input are timed alternately round after round; the row's
subject is the slowest 10x and its baseline that kind's 1x, so the ratio is the worst growth of
time over a tenfold input (12x allows for the fixed costs that shrink in share). The generators
are also `tests/test_budgets.py`'s inputs at 100x.

The times are the process's CPU time (`time.process_time`), not wall-clock: the claim is how the
work grows with the input, and on a small machine shared with other work a neighbour's burst
during one 10x run moved the wall-clock ratio by 2x or more, while the CPU time stays the work's.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from pathlib import Path

from bench.frontend import _pose
from bench.timing import Row, Timing, fmt_s, samples_text, work_dir
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.format import format_source

TARGET = 12.0
ROUNDS = 7
# 1x sizes: a few times the examples' (wave.mar has 2 poses and 5 keys; std.human 26 segments)
SIZES = {"poses": 300, "keys": 1_000, "segments": 1_000}


def poses(n: int) -> str:
    """`n` poses as row (c) writes them (some extending the one before), each on its own lines."""
    out = ["marionette 1", "use std.human", ""]
    for k in range(n):
        out += [*_pose(k), ""]
    return "\n".join(out)


def keys(n: int) -> str:
    out = ["marionette 1", "use std.human", "", "pose up for human { left_arm x 10deg }", "",
           "script long for human {", "  fps 30"]
    out += [f"  key {'up' if k % 2 else 'rest'} then {k % 5}" for k in range(n - 1)]
    out += ["  key rest", "}", "", "scene s {", "  frames 0..59", "  figure a : female_50 { play long from 0 }",
            "}", ""]
    return "\n".join(out)


def segments(n: int) -> str:
    out = ["marionette 1", "", "class flat {"]
    out += [f"  segment s{k} parent root length {1 + k % 9}cm radius 0.5cm  limit x -90deg..90deg" for k in range(n)]
    out += ["}", "", "scene s {", "  frames 0..1", "  figure f : flat { }", "}", ""]
    return "\n".join(out)


KINDS: dict[str, Callable[[int], str]] = {"poses": poses, "keys": keys, "segments": segments}


def _check(path: Path) -> Callable[[], None]:
    def run() -> None:
        diags = Diagnostics()
        if compile_path(path, diags) is None:
            raise AssertionError(f"{path.name} should compile:\n" + "\n".join(diags.render(d) for d in diags.items[:5]))
    return run


def _fmt(path: Path) -> Callable[[], None]:
    text = path.read_text(encoding="utf-8")

    def run() -> None:
        format_source(text, str(path))
    return run


def _interleaved_cpu(fns: dict[str, Callable[[], None]], repeats: int) -> dict[str, Timing]:
    """`bench.timing.interleaved`, timed in CPU seconds of this process (see the module's note)."""
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            gc.collect()
            start = time.process_time()
            fn()
            samples[name].append(time.process_time() - start)
    return {name: Timing(tuple(s)) for name, s in samples.items()}


def run() -> Row:
    work = work_dir("linear")
    fns: dict[str, Callable[[], None]] = {}
    lines: dict[str, int] = {}
    for kind, make in KINDS.items():
        for scale in (1, 10):
            path = work / f"{kind}_{scale}x.mar"
            text = make(SIZES[kind] * scale)
            path.write_text(text, encoding="utf-8")
            lines[f"{kind} {scale}x"] = text.count("\n")
            fns[f"check {kind} {scale}x"] = _check(path)
            fns[f"fmt {kind} {scale}x"] = _fmt(path)
    for fn in fns.values():  # warm-up: the parser is built once a process
        fn()
    times = _interleaved_cpu(fns, ROUNDS)
    ratios = {(tool, kind): times[f"{tool} {kind} 10x"].median / times[f"{tool} {kind} 1x"].median
              for tool in ("check", "fmt") for kind in KINDS}
    worst = max(ratios, key=lambda k: ratios[k])
    tool, kind = worst
    subject, baseline = times[f"{tool} {kind} 10x"], times[f"{tool} {kind} 1x"]
    details = ["Times are CPU seconds of the process (time.process_time), 1x and 10x alternating round after "
               f"round, {ROUNDS} rounds, medians.",
               "Sources: " + ", ".join(f"{k} {lines[k]:,} lines" for k in lines) + "."]
    for (t, k), r in ratios.items():
        one, ten = times[f"{t} {k} 1x"], times[f"{t} {k} 10x"]
        details.append(f"{t} {k}: 1x median {fmt_s(one.median)}, 10x median {fmt_s(ten.median)}, ratio {r:.2f}x "
                       f"(10x: {samples_text(ten)}).")
    return Row("13a", "linear cost: 10x the source, check and fmt", f"{tool} {kind} 10x (the worst)",
               f"{tool} {kind} 1x", subject, baseline, "10x / 1x", ratios[worst], f"<= {TARGET:g}x",
               ratios[worst] <= TARGET, details)
