"""`python -m bench` (`make bench`): run every row, print the table, write bench/RESULTS.md.

Each row times a subject and its baseline in this same run, round after round, and
compares their medians; the targets are the issues' acceptance lines. The machine this
runs on is usually small and shared, so the absolute times move from run to run and
only the ratios are claims.

Each row runs in a fresh interpreter of its own (`--one`), as each `marionette` command
does: what an earlier row left behind (its heap, which the garbage collector walks; a
renderer's threads; warm caches) is no part of the next row's figures.
"""

from __future__ import annotations

import argparse
import math
import pickle
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from bench import (
    bvh_import,
    cloud,
    farm_render,
    fk,
    frontend,
    large_scene,
    large_sources,
    linear,
    live,
    pipeline,
    record_disk,
    render_fps,
    skinning,
    solve,
    whole_body,
)
from bench.machine import describe
from bench.timing import Row, Timing, fmt_s

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
# Issue 2's rows are a, b, c; issue 3's are numbered after it (3a cloud sampling, 3b posing the
# cloud, 3c offscreen render); issue 4's 4a BVH import, 4b the positions-to-angles solver; issue 5's
# 5a the offline tracking pipeline, 5b live latency over a pty.
ROWS: dict[str, Callable[[], Row]] = {"a": large_scene.run, "b": fk.run, "c": frontend.run,
                                     "3a": cloud.run, "3b": skinning.run, "3c": render_fps.run,
                                     "4a": bvh_import.run, "4b": solve.run, "5a": pipeline.run, "5b": live.run}
ROWS["13a"] = linear.run  # issue 13: linear cost, 10x the source for check and fmt
ROWS["13b"] = record_disk.run  # issue 13: the recorder, arrival to disk with chance headers on the line
ROWS["13c"] = large_sources.run  # issue 13: the large reproducers through the CLI, within 5 s
ROWS["14c"] = whole_body.run  # issue 14, item 3: the whole-body marker solver against a per-frame scipy loop
ROWS["18a"] = farm_render.run  # issue 18: a 240-frame cloud render on 2 local Dask workers against one process


HEAD = ["row", "what", "subject", "baseline", "subject median", "baseline median", "ratio", "target", "result"]


def cells(r: Row) -> list[str]:
    ratio = f"{r.ratio:.2f}x" if math.isfinite(r.ratio) else "n/a"
    return [f"({r.key})", r.title, r.subject, r.baseline, _median(r.subject_time), _median(r.baseline_time), ratio,
            f"{r.ratio_name} {r.target}", r.verdict]


def _median(t: Timing) -> str:
    return fmt_s(t.median) if t.samples else "n/a"  # a pending row has no subject timed yet


def table(rows: list[Row]) -> list[str]:
    head = HEAD
    body = [cells(r) for r in rows]
    widths = [max(len(line[i]) for line in [head, *body]) for i in range(len(head))]
    out = [" | ".join(h.ljust(w) for h, w in zip(head, widths, strict=True)),
           "-|-".join("-" * w for w in widths)]
    out += [" | ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)) for line in body]
    return out


def markdown(rows: list[Row], machine: dict[str, str], seconds: float) -> str:
    lines = [
        "# Benchmarks",
        "",
        "Written by `make bench` (`python -m bench`); do not edit by hand. Each row times its subject",
        "against a baseline measured in the same run, alternating the two round after round, and",
        "compares medians. The machine is small and shared with other work, so absolute times move",
        "between runs: the ratios are what the targets (the issues' acceptance lines) judge.",
        "",
        "## Machine",
        "",
        *[f"- {key}: {value}" for key, value in machine.items()],
        "",
        "## Results",
        "",
        "| " + " | ".join(HEAD) + " |",
        "| --- | --- | --- | --- | ---: | ---: | ---: | --- | --- |",
    ]
    for r in rows:
        row = cells(r)
        row[-1] = f"**{row[-1]}**"
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", f"The whole run took {seconds:.0f} s. Ratios are of the medians.", ""]
    for r in rows:
        lines += [f"### ({r.key}) {r.title}", ""]
        lines += [f"- {d}" for d in r.details]
        lines.append("")
    lines += [
        "## Method",
        "",
        "- Each row runs in a fresh interpreter of its own, as each `marionette` command does.",
        "- Wall-clock time (`time.perf_counter`); the garbage collector is left as the code under test",
        "  leaves it (`compile_path` pauses it while it runs, `compiler/collector.py`). Garbage is",
        "  collected before each run of rows (a) and (c), and before each batch of (b)'s short runs.",
        "  One untimed warm-up run of each subject and baseline first, and in (b) one more before each",
        "  batch of short runs, which follows a long run of the loop.",
        "- Generated inputs go to `bench/_work/` (ignored by git); see `bench/large_scene.py` and",
        "  `bench/frontend.py` for the generators and `bench/fk.py` for the kinematics input.",
        "- Each baseline's output is checked against the subject's: (a) the floor's file against the",
        "  compiler's, (b) world transforms to 1e-12, (c) the project's parse trees and positions",
        "  against lark's own `propagate_positions=True`, (3a) the sampler's positions along the axes",
        "  against the floor's draws, (3b) pxr's skinned points against ours to 1e-5 m at every frame.",
        "- Row (3a) has no target in issue 3: its ratio is reported, not judged. Rows (3a) and (3b) are",
        "  in `bench/cloud.py` and `bench/skinning.py`.",
        "- Issue 5's rows judge absolute figures, with their ratios reported: (5a) body-frames a second",
        "  (`bench/pipeline.py`; the floor's codes are checked against what the simulator sent), (5b)",
        "  latency percentiles over the frames of a real pty (`bench/live.py`; decode-only sessions",
        "  alternate with decode + live solve). Their shared take is made by `bench/tracked.py`.",
        "",
    ]
    return "\n".join(lines)


def isolated(key: str) -> Row:
    """Row `key` run by a child interpreter, its Row handed back pickled."""
    with tempfile.TemporaryDirectory(prefix="bench-") as tmp:
        out = Path(tmp) / "row.pickle"
        done = subprocess.run([sys.executable, "-m", "bench", "--one", key, str(out)],
                              cwd=Path(__file__).resolve().parent.parent, check=False)
        if done.returncode != 0 or not out.exists():
            raise SystemExit(f"bench: row ({key}) failed to run (exit {done.returncode})")
        row = pickle.loads(out.read_bytes())
    assert isinstance(row, Row)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="*", metavar="ROW",
                        help=f"rows to run ({', '.join(ROWS)}); default all, and only a full run writes RESULTS.md")
    parser.add_argument("--one", nargs=2, metavar=("ROW", "FILE"), help=argparse.SUPPRESS)  # a child's one row
    args = parser.parse_args(argv)
    if args.one:
        key, out = args.one
        if key not in ROWS:
            parser.error(f"unknown row {key!r}")
        Path(out).write_bytes(pickle.dumps(ROWS[key]()))
        return 0
    unknown = [r for r in args.rows if r not in ROWS]
    if unknown:
        parser.error(f"unknown row {unknown[0]!r} (rows: {', '.join(ROWS)})")
    keys = [k for k in ROWS if k in args.rows] if args.rows else list(ROWS)
    machine = describe()
    start = time.perf_counter()
    rows: list[Row] = []
    for key in keys:
        print(f"bench: row ({key}) ...", file=sys.stderr, flush=True)
        rows.append(isolated(key))
    seconds = time.perf_counter() - start
    print("\n".join(table(rows)))
    if keys == list(ROWS):
        RESULTS.write_text(markdown(rows, machine, seconds), encoding="utf-8")
        print(f"wrote {RESULTS.relative_to(Path.cwd()) if RESULTS.is_relative_to(Path.cwd()) else RESULTS}")
    return 0 if all(r.passed for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
