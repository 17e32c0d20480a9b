"""`marionette import c3d`: the markers of a C3D file as a points take, gaps kept as NaN.

Reading is the `c3d` package's (the well-kept pure-Python reader): it decodes integer and
float files, processor formats and scale factors. This module checks what the file claims
against what it holds (a truncated file is refused before any frame is read), turns the
file's units into metres, and marks a sample missing when the reader flags it invalid
(residual < 0, or NaN coordinates) or when all three coordinates are exactly 0, which is
how Vicon and others write a gap. C3D has no fixed up axis: the lab frame is kept as
recorded (`--up y` turns a +Y-up lab to +Z up).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.exits import Exit
from marionette_lang.core.take import MAX_FRAMES, Take, save_take
from marionette_lang.interchange.bvh_import import UP, output_path, unique

UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "in": 0.0254}
MAX_RATE = 100_000.0


class C3dError(Exception):
    def __init__(self, code: str, message: str, hint: str | None = None):
        super().__init__(message)
        self.code, self.message, self.hint = code, message, hint


def _labels(reader: object, count: int) -> list[str]:
    """POINT:LABELS, continued by LABELS2, LABELS3, ... past 255 points; blanks get `point_N`."""
    raw: list[str] = []
    for key in ("POINT:LABELS", *(f"POINT:LABELS{k}" for k in range(2, 100))):
        param = reader.get(key)  # type: ignore[attr-defined]
        if param is None or len(raw) >= count:
            break
        raw += [str(s) for s in param.string_array]
    names = [s.strip() or f"point_{i + 1}" for i, s in enumerate(raw[:count])]
    names += [f"point_{i + 1}" for i in range(len(names), count)]
    return unique(names, set())


def read_c3d(path: Path) -> tuple[Take, int]:
    """The points take and its count of missing samples; raises C3dError."""
    import c3d

    size = path.stat().st_size
    with path.open("rb") as handle:
        head = handle.read(2)
        if len(head) < 2 or head[1] != 0x50:
            raise C3dError("E115", "not a C3D file (its second byte is not the C3D mark 0x50)",
                           "C3D files start with a 512-byte header; is this another format?")
        handle.seek(0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                reader = c3d.Reader(handle)
        except Exception as exc:  # the reader signals bad headers with many exception types
            raise C3dError("E115", f"not a readable C3D file ({type(exc).__name__}: {exc})",
                           "the header or parameter section is damaged") from None
        # The reader hands out numpy scalars (uint16 for most header words): Python ints, so sums cannot wrap.
        points, rate, first = int(reader.point_used), float(reader.point_rate), int(reader.first_frame)
        frames, last = int(reader.frame_count), int(reader.last_frame)
        if points <= 0:
            raise C3dError("E117", "the file holds no 3D points (POINT:USED is 0)", "analog-only files have no markers")
        if not 0 < rate <= MAX_RATE:
            raise C3dError("E117", f"point rate {rate:g} Hz is not a rate up to {MAX_RATE:g} Hz")
        if not 0 < frames <= MAX_FRAMES:
            raise C3dError("E117", f"{frames:,} frames (first {first}, last {last}) is outside "
                           f"1..{MAX_FRAMES:,}")
        param = reader.get("POINT:UNITS")
        units = param.string_value.strip().lower() if param is not None else "mm"
        if units not in UNITS:
            raise C3dError("E117", f"unknown POINT:UNITS `{units}`", "expected mm, cm, m or in")
        word = 4 if reader.point_scale < 0 else 2
        frame_bytes = (4 * points + int(reader.analog_used) * int(reader.analog_per_frame)) * word
        start = (int(reader.header.data_block) - 1) * 512
        held = max(size - start, 0) // frame_bytes
        if held < frames:
            raise C3dError("E116", f"the file is truncated: it ends in frame {first + held} ({held:,} of {frames:,} "
                           f"frames, {first}..{last}, are complete)", "re-export or re-copy the file")
        raw = np.empty((frames, points, 4), dtype=np.float32)
        got = 0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for got, (_, pts, _) in enumerate(reader.read_frames(copy=False, analog_transform=False), start=1):
                raw[got - 1] = pts[:, :4]
        if got < frames:
            raise C3dError("E116", f"the file is truncated: it ends in frame {first + got}", "re-export the file")
        names = _labels(reader, points)
    xyz = raw[..., :3].astype(np.float64) * UNITS[units]
    missing = (raw[..., 3] < 0) | np.all(raw[..., :3] == 0, axis=-1) | ~np.isfinite(xyz).all(axis=-1)
    xyz[missing] = np.nan
    take = Take("points", rate, tuple(names), "", points=xyz, source=path.name,
                meta={"c3d_units": units, "c3d_first_frame": str(first)})
    return take, int(missing.sum())


def import_c3d(src: Path, output: Path | None = None, *, up: str = "z") -> int:
    """`marionette import c3d`: write the markers as a points take; 0 written, 1 bad input
    (diagnostics printed, nothing written). `up` is the lab's up axis, "z" (kept as recorded) or "y"."""
    diags = Diagnostics()
    out = output_path(output, src, ".npz", diags)
    if out is not None and not src.is_file():
        diags.error("E100", f"cannot read `{src}`: " + ("it is a folder" if src.is_dir() else "no such file"), None,
                    "check the path")
        out = None
    if out is None:
        diags.print()
        return Exit.INPUT_ERROR
    try:
        take, missing = read_c3d(src)
    except C3dError as exc:
        diags.error(exc.code, exc.message, Span(str(src), 1, 1, 1, 2), exc.hint)
        diags.print()
        return Exit.INPUT_ERROR
    except OSError as exc:
        diags.error("E100", f"cannot read `{src}`: {exc.strerror or exc}", None, "check the path")
        diags.print()
        return Exit.INPUT_ERROR
    if up == "y":
        assert take.points is not None
        take = Take("points", take.fps, take.names, "", points=take.points @ UP["y"].T, source=take.source,
                    meta={**take.meta, "c3d_up": "y"})
    save_take(out, take)
    frames, count = take.frame_count, len(take.names)
    print(f"wrote {out} ({count} point{'s' * (count != 1)}, {frames} frame{'s' * (frames != 1)} at {take.fps:g} fps; "
          f"{missing:,} of {frames * count:,} samples missing)")
    return Exit.OK
