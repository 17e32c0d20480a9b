"""The seeded fuzz run of `make test` (issue 13, item 7): every kind of input the command reads.

tests/fuzz_harness.py makes the inputs (mutated and crafted sources, `.npz` and `.mtake` takes,
rig.json, BVH, C3D and TRC files, language server frames) from fixed seeds, so CI sees the same 3,000+
every run, and replays every input that ever failed (tests/fixtures/fuzz/). The inputs run in a few
worker processes at once, each under a 2 GB address-space limit and a 10 s timer per input; the
language server frames go to one real `marionette lsp` subprocess. Every input must exit 0 or 1
(no traceback, MemoryError or hang), say where its error is, and leave nothing behind on error.
`make fuzz` runs the same harness for longer on other seeds (docs/fuzzing.md). FUZZ_KEEP=1 saves
this run's failing inputs as fixtures too; FUZZ_RESULTS=FILE writes every input's outcome there.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path
from typing import Any

import fuzz_harness as harness
import pytest

# The inputs each run gives each kind (seed 0), and the workers they share (two cores: five processes).
COUNTS = {"source": 1300, "npz": 450, "mtake": 400, "rig": 400, "bvh": 400, "c3d": 450, "trc": 400, "lsp": 300}
WORKERS = ("source", "npz,c3d", "mtake", "rig,bvh,trc", "lsp")
HANG_GUARD = 900.0  # seconds for a whole worker: far beyond a passing run, only so a wedged one ends


@pytest.fixture(scope="module")
def results() -> dict[str, list[dict[str, Any]]]:
    procs = {}
    for kinds in WORKERS:
        (count,) = {COUNTS[k] for k in kinds.split(",")}  # a worker runs as many of each of its kinds
        procs[kinds] = harness.spawn(kinds, [0], count, keep=os.environ.get("FUZZ_KEEP") == "1")
    by_kind: dict[str, list[dict[str, Any]]] = {k: [] for k in harness.KINDS}
    for kinds, proc in procs.items():
        for r in harness.collect(proc, kinds, HANG_GUARD):
            by_kind[r["kind"]].append(r)
    if os.environ.get("FUZZ_RESULTS"):  # every row, for a closer look
        Path(os.environ["FUZZ_RESULTS"]).write_text(json.dumps(by_kind, indent=0), encoding="utf-8")
    return by_kind


def _report(kind: str, rows: list[dict[str, Any]]) -> str:
    failed = [r for r in rows if r["outcome"] != "ok"]
    lines = [harness.summary(rows).split("\n")[0] if rows else f"{kind}: no inputs"]
    lines += [f"  {r['outcome']}: {r['name']} [{r.get('where', '')}]: {r['detail']}" for r in failed[:40]]
    if len(failed) > 40:
        lines.append(f"  ... and {len(failed) - 40} more")
    return "\n".join(lines)


@pytest.mark.parametrize("kind", harness.KINDS)
def test_every_input_exits_0_or_1_located_and_leaves_nothing(results: dict[str, list[dict[str, Any]]], kind: str,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    rows = results[kind]
    with capsys.disabled():
        print(f"\nfuzz {_report(kind, rows)}")
    assert len(rows) >= COUNTS[kind], f"{kind}: {len(rows)} inputs ran, fewer than {COUNTS[kind]}"
    failed = [r for r in rows if r["outcome"] != "ok"]
    assert not failed, _report(kind, rows)


def test_the_run_covers_3000_inputs_of_every_kind(results: dict[str, list[dict[str, Any]]],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    rows = [r for kind in harness.KINDS for r in results[kind]]
    with capsys.disabled():
        print("\n" + harness.summary(rows))
    assert len(rows) >= 3000
    assert {r["kind"] for r in rows} == set(harness.KINDS)
    assert all(any(r["exit"] in (0, 1) for r in results[k]) for k in harness.KINDS if k != "lsp")


@pytest.mark.parametrize("kind", [k for k in harness.KINDS if k != "lsp"])
def test_inputs_are_the_same_every_run(kind: str) -> None:
    """Seeds, not the clock, choose the inputs: CI sees one corpus."""
    first = [c.digest() for c in harness.generate(kind, 0, 25)]
    assert first == [c.digest() for c in harness.generate(kind, 0, 25)]
    assert len(set(first)) > 15  # and they differ from each other


def test_language_server_frames_are_the_same_every_run() -> None:
    frames = harness.LspFrames("file:///x/doc.mar")
    make = lambda: [frames.one(random.Random("lsp:0"), f"h0-{n}") for n in range(5)]  # noqa: E731
    assert make() == make()


def test_a_frame_keeps_its_lie_when_the_uri_changes() -> None:
    """Kept frames name a placeholder URI; replayed, the Content-Length moves with it, honest or not."""
    honest = harness.frame({"uri": "file:///placeholder/doc.mar"})
    short = harness.frame({"uri": "file:///placeholder/doc.mar"}, 5)
    new = b"file:///tmp/some/longer/folder/doc.mar"
    for data, lie in ((honest, 0), (short, 5 - len(honest.split(b"\r\n\r\n", 1)[1]))):
        moved = harness.retarget(data, harness.PLACEHOLDER, new)
        head, body = moved.split(b"\r\n\r\n", 1)
        assert int(head.split(b": ")[1]) - len(body) == lie
