"""The report's index.html: the summary tables and a link to every figure.

Plain HTML with no script and no outside resources, so it opens from the folder anywhere, and no
date or path in it, so the same take gives the same page. Lengths are in millimetres, angles in
degrees, times in seconds; each table has an id (overview, markers, worst, limits) to be read by.
"""

from __future__ import annotations

from collections.abc import Sequence
from html import escape

import numpy as np

from marionette_lang.report.folder import MARK
from marionette_lang.report.summary import TOUCH, Summary

CSS = ("body{font-family:sans-serif;margin:2em;max-width:72em}table{border-collapse:collapse;margin:.5em 0 1.5em}"
       "td,th{border:1px solid #ccc;padding:.2em .6em;text-align:right}th{background:#f2f2f2}"
       "td:first-child{text-align:left}img{max-width:100%;border:1px solid #ddd}")


def mm(metres: float) -> str:
    return "–" if not np.isfinite(metres) else f"{metres * 1e3:.2f}"


def _table(ident: str, head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    cells = "".join(f"<th>{escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in row) + "</tr>\n" for row in rows)
    return f'<table id="{ident}">\n<tr>{cells}</tr>\n{body}</table>\n'


def _markers(s: Summary) -> str:
    rows = []
    for m, name in enumerate(s.marker_names):
        row = [name]
        if s.seen is not None and s.longest_gap is not None:
            row += [f"{s.seen[m]:.1%}", f"{s.longest_gap[m] / s.rate:.2f}"]
        if s.marker_rms is not None and s.marker_max is not None:
            row += [mm(s.marker_rms[m]), mm(s.marker_max[m])]
        rows.append(row)
    head = ["marker"] + (["seen", "longest gap (s)"] if s.seen is not None else [])
    head += ["RMS (mm)", "max (mm)"] if s.marker_rms is not None else []
    return _table("markers", head, rows)


def _limits(s: Summary) -> str:
    if not s.contacts:
        return f"<p>No joint came within {np.degrees(TOUCH):g}° of a limit.</p>\n"
    rows = [[c.joint, c.axis, c.bound, f"{np.degrees(c.value):.1f}", str(c.frames), f"{c.frames / s.rate:.2f}",
             f"{c.longest / s.rate:.2f}"] for c in s.contacts]
    return (f"<p>Joint axes within {np.degrees(TOUCH):g}° of a limit (locked axes left out).</p>\n"
            + _table("limits", ["joint", "axis", "bound", "limit (°)", "frames", "time (s)", "longest (s)"], rows))


def page(title: str, summary: Summary, figures: Sequence[tuple[str, str]]) -> str:
    """The index page of `summary`, linking each (file name, caption) of `figures`."""
    s = summary
    overview = [["frames", str(s.frames)], ["rate (Hz)", f"{s.rate:g}"], ["duration (s)", f"{s.frames / s.rate:.2f}"],
                ["markers", str(len(s.marker_names))]]
    if s.marker_rms is not None:
        overview += [["residual RMS (mm)", mm(s.rms)], ["residual max (mm)", mm(s.max)]]
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n{MARK}\n",
             f"<title>{escape(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<h1>{escape(title)}</h1>\n",
             _table("overview", ["", "value"], overview)]
    if s.marker_names:
        parts += ["<h2>Markers</h2>\n", _markers(s)]
    if s.worst:
        parts += ["<h2>Worst frames</h2>\n",
                  _table("worst", ["frame", "time (s)", "RMS (mm)", "max (mm)", "worst marker"],
                         [[str(w.frame), f"{w.frame / s.rate:.3f}", mm(w.rms), mm(w.max), w.marker] for w in s.worst])]
    parts += ["<h2>Joint limits</h2>\n", _limits(s), "<h2>Figures</h2>\n<ul>\n"]
    parts += [f'<li><a href="{escape(name)}">{escape(caption)}</a></li>\n' for name, caption in figures]
    parts.append("</ul>\n")
    for name, caption in figures:
        parts.append(f'<h3>{escape(caption)}</h3>\n<a href="{escape(name)}"><img src="{escape(name)}" '
                     f'alt="{escape(caption)}"></a>\n')
    parts.append("</body>\n</html>\n")
    return "".join(parts)
