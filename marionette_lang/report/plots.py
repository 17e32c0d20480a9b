"""The report's figures: marker residuals over time, the gaps raster, joint angles against their limits.

Drawn with matplotlib's Agg renderer on bare `Figure`s (no pyplot: no window, no global figure
state), under matplotlib's own defaults rather than the user's matplotlibrc, and saved without
the Software tag, so one take gives the same PNG bytes on every run of the same installation.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import matplotlib as mpl
import matplotlib.style
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure

from marionette_lang.report.summary import AXES, Limit, Summary

DPI = 100
WIDTH = 11.0  # inches: 1100 pixels wide at DPI
COLUMNS = 1200  # the gaps raster is pooled to at most this many time bins (a bin is unseen if any frame was)
STYLE = {"svg.hashsalt": "marionette", "font.size": 9.0, "axes.grid": True, "grid.alpha": 0.3}
SEEN, UNSEEN = "#dfe8f1", "#c0392b"
AXIS_COLOURS = ("C0", "C1", "C2")


@contextmanager
def style() -> Iterator[None]:
    """matplotlib's defaults and the report's few changes, whatever the user's matplotlibrc says."""
    with matplotlib.style.context("default"), mpl.rc_context(STYLE):
        yield


def save(fig: Figure, path: Path) -> None:
    """`fig` as a PNG with no metadata that changes between runs or installations."""
    fig.savefig(path, format="png", dpi=DPI, metadata={"Software": None})


def residuals_figure(path: Path, summary: Summary, residuals: np.ndarray) -> None:
    """Each marker's residual over time (mm), its RMS and max in the legend; below, each frame's RMS and max."""
    assert summary.marker_rms is not None and summary.marker_max is not None
    assert summary.frame_rms is not None and summary.frame_max is not None
    time = np.arange(summary.frames) / summary.rate
    count = len(summary.marker_names)
    columns = max(1, -(-count // 24))  # a legend of 24 rows a column: a full-body set stays readable
    fig = Figure(figsize=(WIDTH, max(7.5, 3.0 + 0.17 * -(-count // columns))), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    colours = mpl.colormaps["tab20"]
    for m, name in enumerate(summary.marker_names):
        label = f"{name}  {summary.marker_rms[m] * 1e3:.1f} / {summary.marker_max[m] * 1e3:.1f}"
        top.plot(time, residuals[:, m] * 1e3, lw=0.8, color=colours(m % 20), label=label)
    top.set_ylabel("residual (mm)")
    top.set_title(f"marker residuals: {summary.rms * 1e3:.2f} mm RMS, {summary.max * 1e3:.2f} mm max")
    if summary.marker_names:
        top.legend(title="marker  RMS / max (mm)", loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7,
                   title_fontsize=7, frameon=False, ncols=columns)
    bottom.plot(time, summary.frame_rms * 1e3, lw=0.8, color="k", label="RMS over markers")
    bottom.plot(time, summary.frame_max * 1e3, lw=0.8, color="C3", label="max over markers")
    bottom.set_xlabel("time (s)")
    bottom.set_ylabel("frame (mm)")
    bottom.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    save(fig, path)


def pooled(unseen: np.ndarray, columns: int = COLUMNS) -> np.ndarray:
    """(M, B) from (F, M): frames in B <= columns equal bins, a bin unseen if any of its frames was,
    so a one-frame gap in a long take is still drawn."""
    frames = len(unseen)
    bins = min(frames, columns)
    edges = np.linspace(0, frames, bins + 1).astype(np.int64)
    return np.logical_or.reduceat(unseen, edges[:-1], axis=0).T if frames else unseen.T


def gaps_figure(path: Path, summary: Summary, seen: np.ndarray) -> None:
    """Which marker was unseen when: one row per marker, time across."""
    assert summary.seen is not None
    rows = len(summary.marker_names)
    duration = summary.frames / summary.rate
    fig = Figure(figsize=(WIDTH, 1.2 + 0.22 * max(rows, 1)), layout="constrained")
    ax = fig.subplots()
    ax.imshow(pooled(~seen), aspect="auto", interpolation="nearest", cmap=ListedColormap([SEEN, UNSEEN]),
              vmin=0, vmax=1, extent=(0.0, duration, rows - 0.5, -0.5))
    ax.set_yticks(range(rows), [f"{n} ({s:.0%})" for n, s in zip(summary.marker_names, summary.seen, strict=True)],
                  fontsize=7)
    ax.grid(False)
    ax.set_xlabel("time (s)")
    ax.set_title("unseen samples in red; each marker's share of frames seen in brackets")
    save(fig, path)


def angles_figure(path: Path, title: str, rate: float, joint_names: Sequence[str], angles: np.ndarray,
                  limits: Sequence[Sequence[Limit]] | None) -> None:
    """One row per joint of a group, one column per axis: the angle in degrees, what lies beyond
    each limit shaded, a locked axis's value dashed."""
    rows = len(joint_names)
    time = np.arange(len(angles)) / rate
    fig = Figure(figsize=(WIDTH, 0.6 + 1.5 * rows), layout="constrained")
    grid = np.asarray(fig.subplots(rows, 3, sharex=True, squeeze=False))
    fig.suptitle(title)
    for s, name in enumerate(joint_names):
        for a in range(3):
            ax = grid[s, a]
            values = np.degrees(angles[:, s, a])
            ax.plot(time, values, lw=0.9, color=AXIS_COLOURS[a])
            limit = None if limits is None else limits[s][a]
            if limit is not None:
                lo, hi = np.degrees(limit[0]), np.degrees(limit[1])
                finite = values[np.isfinite(values)]
                low = min(lo, float(finite.min())) if len(finite) else lo
                high = max(hi, float(finite.max())) if len(finite) else hi
                margin = max(0.1 * (high - low), 2.0)
                if hi > lo:
                    ax.axhspan(low - margin, lo, color="0.5", alpha=0.25, lw=0)
                    ax.axhspan(hi, high + margin, color="0.5", alpha=0.25, lw=0)
                else:
                    ax.axhline(lo, color="0.3", lw=0.8, ls="--")
                ax.set_ylim(low - margin, high + margin)
            ax.set_title(f"{name} {AXES[a]}" + ("" if limit is not None else " (unbounded)"), fontsize=8)
            if a == 0:
                ax.set_ylabel("deg")
    for ax in grid[-1]:
        ax.set_xlabel("time (s)")
    save(fig, path)
