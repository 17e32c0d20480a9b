"""Drawing `AngleCurves` with matplotlib: one panel a segment, one line an axis, keys marked,
limits shaded, each source's span labelled. Bare `Figure`s on the Agg renderer (no pyplot, no
window, no global state), under matplotlib's defaults rather than the user's matplotlibrc."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import matplotlib as mpl
import matplotlib.style
import numpy as np
from matplotlib.figure import Figure

from marionette_lang.graphs.curves import AXES, AngleCurves

DPI = 100
WIDTH = 10.0  # inches
ROW = 1.9  # inches a panel
STYLE = {"svg.hashsalt": "marionette", "font.size": 8.0, "axes.grid": True, "grid.alpha": 0.3}
AXIS_COLOURS = ("#d62728", "#2ca02c", "#1f77b4")  # x red, y green, z blue, as the viewports draw axes
SPAN_SHADES = ("#f2f2f2", "#e3e9f2")
FORMATS = {".png": "png", ".svg": "svg"}


@contextmanager
def style() -> Iterator[None]:
    with matplotlib.style.context("default"), mpl.rc_context(STYLE):
        yield


def curve_gid(segment: str, axis: str) -> str:
    """The id of a curve's Line2D (and its SVG element): `segment.axis`."""
    return f"{segment}.{axis}"


def curves_figure(curves: AngleCurves) -> Figure:
    """The plot: a panel per segment (top to bottom in `curves.segments` order)."""
    rows = max(len(curves.segments), 1)
    with style():
        fig = Figure(figsize=(WIDTH, 0.9 + ROW * rows), dpi=DPI, layout="constrained")
        panels = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
        frames = curves.frames
        keys = sorted({k for span in curves.spans for k in span.keys})
        for s, (ax, segment) in enumerate(zip(panels, curves.segments, strict=False)):
            for n, span in enumerate(curves.spans):
                ax.axvspan(span.first - 0.5, span.last + 0.5, color=SPAN_SHADES[n % 2], zorder=0, lw=0)
            for k in keys:
                ax.axvline(k, color="0.55", lw=0.6, ls=":", zorder=1)
            for a, axis in enumerate(AXES):
                colour = AXIS_COLOURS[a]
                limit = curves.limits[s][a]
                if limit is not None:
                    lo, hi = limit
                    if hi > lo:
                        ax.axhspan(lo, hi, color=colour, alpha=0.08, lw=0, zorder=1)
                    ax.axhline(lo, color=colour, alpha=0.35, lw=0.6, ls="--", zorder=1)
                    ax.axhline(hi, color=colour, alpha=0.35, lw=0.6, ls="--", zorder=1)
                values = curves.angles[:, s, a]
                ax.plot(frames, values, color=colour, lw=1.3, label=axis, gid=curve_gid(segment, axis), zorder=3)
                if keys:
                    at = np.searchsorted(frames, np.round(keys))
                    at = at[(at < len(frames))]
                    ax.plot(frames[at], values[at], ls="none", marker="o", ms=3.5, color=colour, zorder=4,
                            gid=f"keys:{curve_gid(segment, axis)}")
            ax.set_ylabel(f"{segment}\n(deg)")
            ax.margins(x=0)
        top = panels[0]
        for span in curves.spans:
            top.annotate(f"{span.label}  {span.first}..{span.last}", xy=((span.first + span.last) / 2, 1.0),
                         xycoords=("data", "axes fraction"), xytext=(0, 3), textcoords="offset points",
                         ha="center", va="bottom", fontsize=7.5, clip_on=False)
        top.legend(loc="upper right", ncols=3, fontsize=7, framealpha=0.8)
        panels[-1].set_xlabel("scene frame")
        fig.suptitle(f"scene {curves.scene}, figure {curves.figure}: joint angles "
                     f"(keys dotted, limits shaded)", fontsize=9)
    return fig


def save_figure(fig: Figure, path: Path) -> None:
    """PNG or SVG by `path`'s extension, without the metadata that changes between runs, written
    whole or not at all (core.outputs.write_atomic)."""
    from marionette_lang.core.outputs import write_atomic

    fmt = FORMATS[path.suffix.lower()]
    metadata = {"Software": None} if fmt == "png" else {"Date": None, "Creator": None}
    with style():
        write_atomic(path, lambda handle: fig.savefig(handle, format=fmt, dpi=DPI, metadata=metadata))


def curves_table(curves: AngleCurves) -> str:
    """The data behind the plot as CSV: `frame`, then `segment.axis` columns in degrees, each
    value as Python's shortest round-tripping repr (so reading it back gives the same floats)."""
    header = ["frame"] + [curve_gid(s, a) for s in curves.segments for a in AXES]
    lines = [",".join(header)]
    flat = curves.angles.reshape(len(curves.frames), -1)
    for frame, row in zip(curves.frames, flat, strict=True):
        lines.append(",".join([f"{int(frame)}"] + [repr(float(v)) for v in row]))
    return "\n".join(lines) + "\n"
