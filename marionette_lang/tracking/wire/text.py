"""The tracker protocol's text form (docs/tracker-protocol.md): one line per frame, for a terminal.

A line carries exactly what a binary frame carries, so a frame read from either form encodes to
the same bytes. It has no CRC: its reader is a person, and a typo is an error with a column.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

import numpy as np

from marionette_lang.tracking.wire.protocol import VERSION, Frame, ProtocolError, encode_frame, samples

TEXT_HEADER = f"marionette-tracker {VERSION}"
_HEADER = re.compile(r"marionette-tracker ([0-9]+)")
_TIME = re.compile(r"t=([0-9]+)us")
_CAMERA = re.compile(r"c([0-9]+):")
_SAMPLE = re.compile(r"([0-9]{1,6}):\((?:([0-9]{1,6}),([0-9]{1,6})|(-))\)")


def format_text(frame: Frame) -> str:
    """`F 123 t=1025000us c0: 1:(2048,1031) 2:(-) c1: ...`; refuses what the wire cannot carry."""
    encode_frame(frame)
    parts = [f"F {frame.number} t={frame.time_us}us"]
    for c, cam in enumerate(frame.cameras):
        parts.append(f"c{c}:")
        parts.extend(f"{i}:({u},{v})" if seen else f"{i}:(-)" for i, u, v, seen in cam.tolist())
    return " ".join(parts)


def parse_text(line: str) -> Frame:
    """The frame on one line; ProtocolError naming the column of the first thing wrong."""
    tokens = [(m.group(), m.start() + 1) for m in re.finditer(r"\S+", line)]
    if len(tokens) < 3 or tokens[0][0] != "F":
        raise ProtocolError("column 1: a frame line reads `F NUMBER t=TIMEus c0: ID:(U,V) ID:(-) ...`")
    number = _whole(tokens[1], tokens[1][0] if re.fullmatch("[0-9]+", tokens[1][0]) else None, 1 << 32, "frame number")
    time_us = _whole(tokens[2], m.group(1) if (m := _TIME.fullmatch(tokens[2][0])) else None, 1 << 64, "time")
    cameras: list[list[tuple[int, int, int, bool]]] = []
    for token in tokens[3:]:
        text, col = token
        if m := _CAMERA.fullmatch(text):
            if int(m.group(1)) != len(cameras):
                raise ProtocolError(f"column {col}: camera `{text}` is out of order (expected c{len(cameras)}:)")
            cameras.append([])
        elif (m := _SAMPLE.fullmatch(text)) and cameras:
            seen = m.group(4) is None
            cameras[-1].append((int(m.group(1)), int(m.group(2) or 0), int(m.group(3) or 0), seen))
        else:
            raise ProtocolError(f"column {col}: `{text}` is not a camera (c0:) or a sample (ID:(U,V) or ID:(-))"
                                if cameras else f"column {col}: expected c0: before the first sample")
    cams = []
    for c, rows in enumerate(cameras):
        ids, u, v, seen = (np.array(column, np.int64) for column in zip(*rows, strict=True)) if rows else ([],) * 4
        try:
            cams.append(samples(ids, u, v, np.asarray(seen, bool)))
        except ProtocolError as exc:
            raise ProtocolError(f"camera c{c}: {exc}") from None
    frame = Frame(number, time_us, tuple(cams))
    try:
        encode_frame(frame)
    except ProtocolError as exc:
        raise ProtocolError(f"frame {number}: {exc}") from None
    return frame


def read_text(lines: Iterable[str], where: str = "<text>") -> list[Frame]:
    """A whole text recording: the header line first, then frames; blank lines and `#` comments skip."""
    frames: list[Frame] = []
    seen_header = False
    for number, line in enumerate(lines, 1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        if not seen_header:
            m = _HEADER.fullmatch(stripped)
            if m is None:
                raise ProtocolError(f"{where}:{number}: expected the header `{TEXT_HEADER}`, not `{stripped[:40]}`")
            if int(m.group(1)) != VERSION:
                raise ProtocolError(f"{where}:{number}: text form version {m.group(1)} is not supported "
                                    f"(this is version {VERSION})")
            seen_header = True
            continue
        try:
            frames.append(parse_text(line.rstrip("\r\n")))
        except ProtocolError as exc:
            raise ProtocolError(f"{where}:{number}: {exc}") from None
    return frames


def _whole(token: tuple[str, int], digits: str | bool | None, limit: int, what: str) -> int:
    if not digits or int(digits) >= limit:
        raise ProtocolError(f"column {token[1]}: `{token[0]}` is not a {what} (0..{limit - 1}"
                            f"{', written t=...us' if what == 'time' else ''})")
    return int(digits)
