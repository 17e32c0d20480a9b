"""Timing helpers: medians of repeated wall-clock runs, garbage collection kept out of the way."""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

WORK = Path(__file__).resolve().parent / "_work"


@dataclass(frozen=True)
class Timing:
    samples: tuple[float, ...]

    @property
    def median(self) -> float:
        return statistics.median(self.samples)


def measure(fn: Callable[[], object], repeats: int, warmup: int = 0) -> Timing:
    """Run `fn` `warmup` times untimed, then `repeats` times back to back, keeping every
    wall-clock time.

    Garbage is collected once before the batch, not before each call: a full collection
    walks every object and leaves the caches cold, which costs a call of a few milliseconds
    a third of its time and is no part of what it does."""
    gc.collect()
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return Timing(tuple(samples))


def interleaved(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, Timing]:
    """Time several functions in turn, round after round, so a noisy neighbour hurts them alike
    (for calls of a second or so: garbage is collected before each)."""
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            gc.collect()
            start = time.perf_counter()
            fn()
            samples[name].append(time.perf_counter() - start)
    return {name: Timing(tuple(s)) for name, s in samples.items()}


def work_dir(name: str) -> Path:
    path = WORK / name
    path.mkdir(parents=True, exist_ok=True)
    return path


@dataclass
class Row:
    """One line of the results table: a subject timed against its baseline in the same run."""

    key: str  # "a", "b", "c"
    title: str
    subject: str
    baseline: str
    subject_time: Timing
    baseline_time: Timing
    ratio_name: str  # what the ratio divides, e.g. "compile / floor"
    ratio: float  # from the medians
    target: str  # e.g. "<= 3.0"
    passed: bool
    details: list[str]  # sizes, checks done, extra measurements: lines for RESULTS.md

    @property
    def verdict(self) -> str:
        return "pass" if self.passed else "FAIL"


def fmt_s(seconds: float) -> str:
    return f"{seconds * 1e3:.1f} ms" if seconds < 1 else f"{seconds:.2f} s"


def samples_text(t: Timing) -> str:
    return ", ".join(fmt_s(s) for s in t.samples)
