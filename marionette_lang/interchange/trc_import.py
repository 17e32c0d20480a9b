"""`marionette import trc`: the markers of a TRC file (OpenSim's text marker format) as a points take.

A TRC file is three header lines (`PathFileType 4 (X/Y/Z) name`, then a line of keys and a line of
their values: DataRate, CameraRate, NumFrames, NumMarkers, Units, ...), a line of marker names
(`Frame#`, `Time`, then each name above its X column), a line of `X1 Y1 Z1 X2 ...`, and one row per
frame: the frame number, the time and three coordinates per marker. Fields are separated by tabs
(OpenSim) or commas (some exporters); trailing empty fields are padding. A coordinate that is empty
or NaN is missing, and so is a marker whose three coordinates are exactly 0, as for C3D. The take is
what `import c3d` makes of the same trial: the same names rule, units to metres, the lab frame kept
(`--up y` turns a +Y-up lab, OpenSim's, to +Z up). Errors name their line and column.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.exits import Exit
from marionette_lang.core.take import MAX_FRAMES, Take, save_take
from marionette_lang.interchange.bvh import decode
from marionette_lang.interchange.bvh_import import UP, output_path, read_input, unique
from marionette_lang.interchange.c3d_import import MAX_RATE, UNITS

MAX_TRC_BYTES = 1 << 28  # 256 MB of text: hours of markers; a larger file is refused, not read
_KEYS = ("DataRate", "NumMarkers", "Units")


class TrcError(Exception):
    def __init__(self, code: str, message: str, line: int, col: int = 1, width: int = 1, hint: str | None = None):
        super().__init__(message)
        self.code, self.message, self.hint = code, message, hint
        self.line, self.col, self.width = line, col, width


def _fields(line: str, sep: str) -> list[str]:
    out = line.split(sep)
    while out and not out[-1].strip():
        out.pop()
    return out


def _col(fields: list[str], k: int) -> int:
    """The 1-based column where field k starts."""
    return sum(len(f) + 1 for f in fields[:k]) + 1


def _header(lines: list[str], sep: str) -> tuple[float, int, str, int | None]:
    """DataRate, NumMarkers, Units and NumFrames (None when absent) from lines 2 and 3."""
    if len(lines) < 5:
        raise TrcError("E118", f"the file ends after {len(lines)} line(s), inside the TRC header", len(lines) or 1,
                       hint="a TRC file has five header lines: PathFileType, the keys, their values, the "
                       "marker names and X1 Y1 Z1 ...")
    keys = [k.strip() for k in _fields(lines[1], sep)]
    values = _fields(lines[2], sep)
    found = dict(zip(keys, values, strict=False))
    for key in _KEYS:
        if key not in found:
            raise TrcError("E118", f"the header has no `{key}` value", 2, 1, max(len(lines[1]), 1),
                           "line 2 names the header's values (DataRate CameraRate NumFrames NumMarkers Units "
                           "...) and line 3 gives them")
    at = {k: keys.index(k) for k in _KEYS}

    def number(key: str) -> float:
        text = found[key].strip()
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise TrcError("E118", f"`{key}` is `{text}`, not a number", 3, _col(values, at[key]), max(len(text), 1),
                           "line 3 gives the values that line 2 names")
        return value

    rate, markers = number("DataRate"), number("NumMarkers")
    if not 0 < rate <= MAX_RATE:
        raise TrcError("E118", f"`DataRate` {rate:g} is not a rate up to {MAX_RATE:g} Hz", 3,
                       _col(values, at["DataRate"]), hint="DataRate is the marker rate in Hz, such as 100")
    if markers != int(markers) or not 0 < markers <= 100_000:
        raise TrcError("E118", f"`NumMarkers` {markers:g} is not a whole number from 1 to 100,000", 3,
                       _col(values, at["NumMarkers"]), hint="NumMarkers counts the names on line 4")
    units = found["Units"].strip()
    if units.lower() not in UNITS:
        raise TrcError("E118", f"unknown Units `{units}`", 3, _col(values, at["Units"]), max(len(units), 1),
                       "expected mm, cm, m or in")
    announced = found.get("NumFrames", "").strip()
    return rate, int(markers), units.lower(), int(announced) if announced.isdigit() else None


def read_trc(data: bytes, path: str) -> tuple[Take, int, int | None]:
    """The points take, its count of missing samples and the header's NumFrames; raises TrcError."""
    text = decode(data)
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    lines = [ln.rstrip("\r") for ln in lines]
    if not lines or not lines[0].startswith("PathFileType"):
        raise TrcError("E118", "not a TRC file (its first line does not start with `PathFileType`)", 1, 1,
                       max(len(lines[0].split()[0]) if lines and lines[0].split() else 1, 1),
                       "TRC files start with `PathFileType 4 (X/Y/Z) name`; is this another format?")
    sep = "\t" if "\t" in lines[0] else ","
    rate, count, units, announced = _header(lines, sep)
    heads = _fields(lines[3], sep)
    names = [h.strip() for h in heads[2:] if h.strip()]
    if len(names) != count:
        raise TrcError("E118", f"line 4 names {len(names)} marker(s), but `NumMarkers` is {count}", 4, 1,
                       max(len(lines[3]), 1), "line 4 is `Frame#`, `Time` and each marker's name above its X column")
    width = 2 + 3 * count
    rows = [(n, ln) for n, ln in enumerate(lines[5:], start=6) if ln.strip(sep + " \t")]  # not blank or padding
    if not rows:
        raise TrcError("E119", "the file holds no frames", len(lines), hint="each frame is a row after line 5")
    if len(rows) > MAX_FRAMES:
        raise TrcError("E119", f"{len(rows):,} frames, over the limit of {MAX_FRAMES:,}", rows[MAX_FRAMES][0])
    need = len(rows) * count * 24  # bytes of the (F, P, 3) coordinates, checked before they are allocated:
    if need > 16 * len(data) + (1 << 26):  # rows that end early could claim far more than the file holds
        raise TrcError("E119", f"{len(rows):,} frames of {count:,} markers would take {need / 1e9:.1f} GB, far "
                       "more than the file's values", rows[0][0], hint="most rows end early: is NumMarkers right?")
    xyz = np.empty((len(rows), count, 3))
    flat = xyz.reshape(len(rows), -1)
    first = None
    for f, (n, ln) in enumerate(rows):
        fields = _fields(ln, sep)
        if len(fields) > width or len(fields) < 2 or (len(fields) < width and f == len(rows) - 1):
            raise TrcError("E119", f"line {n} holds {len(fields)} fields; each frame has {width} (Frame#, Time "
                           f"and 3 x {count} coordinates)", n, 1, max(len(ln), 1),
                           "the file is truncated: re-export it" if len(fields) < width else
                           "every frame is one row: its number, its time and X Y Z for each marker")
        fields += [""] * (width - len(fields))  # a row may stop early where its last markers are missing
        for k, field in enumerate(fields):
            s = field.strip()
            value = math.nan if s == "" else _float(s)
            if value is None or (k >= 2 and math.isinf(value)) or (k < 2 and not math.isfinite(value)):
                raise TrcError("E119", f"`{s}` is not a number", n, _col(fields, k), max(len(field), 1),
                               "coordinates are decimal numbers; a missing one is empty or NaN")
            if k >= 2:
                flat[f, k - 2] = value
            elif k == 0 and first is None:
                first = value
    xyz *= UNITS[units]
    missing = np.isnan(xyz).any(axis=-1) | np.all(xyz == 0, axis=-1)
    xyz[missing] = np.nan
    take = Take("points", rate, tuple(unique(names, set())), "", points=xyz, source=Path(path).name,
                meta={"trc_units": units, "trc_first_frame": f"{first:g}" if first is not None else ""})
    return take, int(missing.sum()), announced


def _float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def import_trc(src: Path, output: Path | None = None, *, up: str = "z") -> int:
    """`marionette import trc`: write the markers as a points take; 0 written, 1 bad input (diagnostics
    printed, nothing written). `up` is the lab's up axis, "z" (kept as recorded) or "y"."""
    diags = Diagnostics()
    out = output_path(output, src, ".npz", diags)
    data = read_input(src, diags, MAX_TRC_BYTES) if out is not None else None
    if out is None or data is None:
        diags.print()
        return Exit.INPUT_ERROR
    try:
        take, missing, announced = read_trc(data, str(src))
    except TrcError as exc:
        diags.sources[str(src)] = decode(data)
        diags.error(exc.code, exc.message, Span(str(src), exc.line, exc.col, exc.line, exc.col + exc.width), exc.hint)
        diags.print()
        return Exit.INPUT_ERROR
    if up == "y":
        assert take.points is not None
        take = Take("points", take.fps, take.names, "", points=take.points @ UP["y"].T, source=take.source,
                    meta={**take.meta, "trc_up": "y"})
    save_take(out, take)
    frames, count = take.frame_count, len(take.names)
    note = f" (the header announces {announced:,})" if announced is not None and announced != frames else ""
    print(f"wrote {out} ({count} point{'s' * (count != 1)}, {frames} frame{'s' * (frames != 1)}{note} at "
          f"{take.fps:g} fps; {missing:,} of {frames * count:,} samples missing)")
    return Exit.OK
