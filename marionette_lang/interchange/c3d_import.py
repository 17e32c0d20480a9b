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

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.exits import Exit
from marionette_lang.core.inputs import InputError, check_input, open_input
from marionette_lang.core.take import MAX_FRAMES, Take, save_take
from marionette_lang.interchange.bvh_import import UP, output_path, unique

UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "in": 0.0254}
MAX_RATE = 100_000.0
MAX_C3D_BYTES = 1 << 32  # the file itself, checked before it is opened
PROCESSORS = (84, 85, 86)  # the parameter section's 4th byte: Intel, DEC, MIPS


class C3dError(Exception):
    def __init__(self, code: str, message: str, hint: str | None = None):
        super().__init__(message)
        self.code, self.message, self.hint = code, message, hint


# What the c3d package raises on a damaged file is anything: its own checks are asserts ("SCALE: cannot get
# value as float32 array"), damaged words reach numpy and struct as overflows (a uint16 frame count), short
# buffers ("buffer is smaller than requested size") and impossible shapes, and unhandled cases end in
# UnboundLocalError or AttributeError. So every Exception is caught, but only around calls into the package
# (`_reading`), so an error in this module's own code stays a traceback.
_DAMAGED = "the header or parameter section is damaged"
_FRAMES_DAMAGED = "the parameter section (which the frames are read by) or the data section is damaged"


@contextmanager
def _reading(doing: str, hint: str = _DAMAGED) -> Iterator[None]:
    """Around calls into the c3d package: their failure on a damaged file, while `doing`, is an E115."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    except Exception as exc:
        why = " ".join(str(exc).split())
        why = why if len(why) <= 160 else why[:157] + "..."
        raise C3dError("E115", f"not a readable C3D file: {doing} failed ({type(exc).__name__}: {why})",
                       hint) from None


def _labels(reader: Any, count: int) -> list[str]:
    """POINT:LABELS, continued by LABELS2, LABELS3, ... past 255 points; blanks get `point_N`."""
    raw: list[str] = []
    for key in ("POINT:LABELS", *(f"POINT:LABELS{k}" for k in range(2, 100))):
        with _reading("reading its point labels"):
            param = reader.get(key)
            strings = None if param is None or len(raw) >= count else list(param.string_array)
        if strings is None:
            break
        raw += [str(s) for s in strings]
    names = [s.strip() or f"point_{i + 1}" for i, s in enumerate(raw[:count])]
    names += [f"point_{i + 1}" for i in range(len(names), count)]
    return unique(names, set())


def _frames(reader: Any) -> Iterator[np.ndarray]:
    """The reader's frames' points, each step of its iterator inside `_reading`: a damaged data block
    fails there, while what the caller does with a frame is outside it."""
    with _reading("reading its frames", _FRAMES_DAMAGED):
        frames = reader.read_frames(copy=False, analog_transform=False)
    while True:
        with _reading("reading its frames", _FRAMES_DAMAGED):
            item = next(frames, None)
        if item is None:
            return
        yield item[1]


def _processor_problem(handle: BinaryIO, block: int) -> str | None:
    """Why the parameter section's processor byte is not one the reader knows, or None. Checked before
    the reader is made: it leaves an unknown type unhandled and fails with an UnboundLocalError."""
    if block < 1:
        return f"its header puts the parameter section at block {block}"
    handle.seek((block - 1) * 512 + 3)
    byte = handle.read(1)
    if not byte:
        return f"it ends before its parameter section (block {block})"
    if byte[0] not in PROCESSORS:
        return f"its processor type {byte[0]} is not Intel (84), DEC (85) or MIPS (86)"
    return None


def _units(reader: Any) -> str:
    """POINT:UNITS (mm when absent or blank): one string, or one per point (an Optotrak file says `mm` for
    each) when they all agree."""
    with _reading("reading its point units"):
        param = reader.get("POINT:UNITS")
        if param is None:
            return "mm"
        many = len(param.dimensions) >= 2
        raw = [str(u) for u in param.string_array.ravel()] if many else [str(param.string_value)]
    found = sorted({u.strip().lower() for u in raw if u.strip()}) or ["mm"]
    if len(found) > 1:
        raise C3dError("E117", f"POINT:UNITS gives the points different units ({', '.join(found)})",
                       "all points of a C3D file share one unit: mm, cm, m or in")
    if found[0] not in UNITS:
        raise C3dError("E117", f"unknown POINT:UNITS `{found[0]}`", "expected mm, cm, m or in")
    return found[0]


def _point_reader(handle: BinaryIO) -> Any:
    """The c3d package's Reader, less two of its failures on files that other tools write and read.

    - `read_frames` computes ANALOG:SCALE and OFFSET even when asked not to apply them, and fails when
      they are scalars (as ezc3d writes them for one analog channel). Analogs are not imported, so the
      transform is the identity here.
    - The first and last frames come from TRIAL:ACTUAL_START_FIELD and ACTUAL_END_FIELD, read as two
      16-bit words; Theia3D writes them with dimensions [2, 1], which the reader cannot shape. A field
      it cannot read gives way to the header's frame numbers."""
    import c3d

    class PointReader(c3d.Reader):  # type: ignore[misc]
        def get_analog_transform(self) -> tuple[np.ndarray, np.ndarray]:
            shape = (int(self.analog_used), int(self.analog_per_frame))
            return np.ones(shape), np.zeros(shape, dtype=int)

        @property
        def first_frame(self) -> int:
            try:
                return int(super().first_frame)
            except Exception:  # a field of another shape or type than the reader expects
                return int(self.header.first_frame)

        @property
        def last_frame(self) -> int:
            try:
                return int(super().last_frame)
            except Exception:
                return int(self.header.last_frame)

    return PointReader(handle)


def read_c3d(path: Path) -> tuple[Take, int]:
    """The points take and its count of missing samples; raises C3dError."""
    try:
        handle = open_input(path, MAX_C3D_BYTES)
    except InputError as exc:
        raise C3dError("E100", f"cannot read `{path}`: {exc.reason}", "check the path") from None
    size = os.fstat(handle.fileno()).st_size
    with handle:
        head = handle.read(2)
        if len(head) < 2 or head[1] != 0x50:
            raise C3dError("E115", "not a C3D file (its second byte is not the C3D mark 0x50)",
                           "C3D files start with a 512-byte header; is this another format?")
        why = _processor_problem(handle, head[0])
        if why is not None:
            raise C3dError("E115", f"not a readable C3D file: {why}", _DAMAGED)
        handle.seek(0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                reader = _point_reader(handle)
        except Exception as exc:  # the reader signals bad headers with many exception types
            raise C3dError("E115", f"not a readable C3D file ({type(exc).__name__}: {exc})", _DAMAGED) from None
        # The reader hands out numpy scalars (uint16 for most header words): Python ints, so sums cannot
        # wrap, and the frame count is taken from the first and last frames here (the reader's own
        # frame_count subtracts them as uint16 and overflows on a damaged header).
        with _reading("reading its header and parameters"):
            points = int(reader.point_used)
        if points <= 0:
            raise C3dError("E117", "the file holds no 3D points (POINT:USED is 0)", "analog-only files have no markers")
        with _reading("reading its header and parameters"):
            rate = float(reader.point_rate)
            first, last = int(reader.first_frame), int(reader.last_frame)
        frames = last - first + 1
        if not 0 < rate <= MAX_RATE:
            raise C3dError("E117", f"point rate {rate:g} Hz is not a rate up to {MAX_RATE:g} Hz")
        if not 0 < frames <= MAX_FRAMES:
            raise C3dError("E117", f"{frames:,} frames (first {first}, last {last}) is outside "
                           f"1..{MAX_FRAMES:,}")
        units = _units(reader)
        with _reading("reading its header and parameters"):
            scale, analog = float(reader.point_scale), int(reader.analog_used)
            per_frame, data_block = int(reader.analog_per_frame), int(reader.header.data_block)
        if per_frame < 0:
            raise C3dError("E117", f"ANALOG:RATE is {per_frame} samples per frame, below 0",
                           "the analog rate is a whole multiple of the point rate")
        word = 4 if scale < 0 else 2
        frame_bytes = (4 * points + analog * per_frame) * word
        start = (data_block - 1) * 512
        held = max(size - start, 0) // frame_bytes
        if held < frames:
            raise C3dError("E116", f"the file is truncated: it ends in frame {first + held} ({held:,} of {frames:,} "
                           f"frames, {first}..{last}, are complete)", "re-export or re-copy the file")
        raw = np.empty((frames, points, 4), dtype=np.float32)
        got = 0
        for got, pts in enumerate(_frames(reader), start=1):
            if got > frames:  # more than first..last announced: the reader and this count disagree
                raise C3dError("E115", f"not a readable C3D file: it holds more than its {frames:,} frames "
                               f"({first}..{last})", _DAMAGED)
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
    problem = check_input(src, MAX_C3D_BYTES) if out is not None else None
    if problem is not None:
        diags.error("E100", f"cannot read `{src}`: {problem}", None, "check the path")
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
