"""The tracker's wire protocol (docs/tracker-protocol.md): the frame layout, events and encoding.

The controller sends one frame per LED cycle down a serial line, as the thesis's Apple II did over
RS-232. Every frame carries a sync word, its length and a CRC, so a reader that starts mid-stream
or loses bytes finds the next frame by itself, and the frame number exposes what was lost. One
vectorised scan (tracking.protocol_decode) serves both the live `Decoder` and `decode_all`, so
they cannot disagree.
"""

from __future__ import annotations

import binascii
import enum
import struct
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

VERSION = 1
SYNC = b"\xfa\xce"
BAUD = 921_600
MAX_CAMERAS = 8
MAX_SAMPLES = 128  # per camera: ids are 7 bits
MAX_CODE = 4095  # u and v are 12 bits, as the Op-Eye digitised them
MISSING = -1  # the code of an unseen spot, as tracking.optics.camera.quantize writes it
HEADER = 18  # sync, version, length, camera count, frame number, timestamp
MAX_FRAME = HEADER + MAX_CAMERAS + 4 * MAX_CAMERAS * MAX_SAMPLES + 2  # 4124, for every version
HINT_AFTER = 8192  # bytes without a valid frame before the baud-rate hint: about 90 ms at 921,600
SAMPLE = np.dtype([("id", "u1"), ("u", "<u2"), ("v", "<u2"), ("seen", "?")])
_HEAD = struct.Struct("<BHBIQ")  # what follows the sync word


class ProtocolError(ValueError):
    """A frame the wire cannot carry, or a text line that cannot be read; the message names the field."""


class EventKind(enum.StrEnum):
    GARBAGE = "garbage"  # bytes that were not part of any frame
    CRC = "crc"  # a frame whose CRC did not match: dropped
    TRUNCATED = "truncated"  # a frame cut short by the next frame or by the end of the stream
    VERSION = "version"  # a whole, CRC-checked frame of another protocol version: skipped
    LOST = "lost"  # frame numbers skipped
    DUPLICATE = "duplicate"  # a frame number repeated (the frame is still returned)
    REWIND = "rewind"  # the frame number went back (controller restarted?)
    TIME = "time"  # the timestamp went back
    BAUD = "baud"  # no valid frame for a long run of bytes


_ERRORS = {EventKind.CRC, EventKind.TRUNCATED, EventKind.VERSION, EventKind.LOST, EventKind.BAUD}


@dataclass(frozen=True)
class DecodeEvent:
    """Something the decoder noticed; `offset` counts bytes from the start of the stream."""

    kind: EventKind
    offset: int
    frame_number: int | None
    count: int  # bytes (garbage, crc, truncated), frames (lost, duplicate) or 1
    message: str
    hint: str = ""

    @property
    def level(self) -> str:
        return "error" if self.kind in _ERRORS else "warning"

    def render(self, source: str = "tracker") -> str:
        """SPEC section 7's shape: `source:offset: level[kind]: message`, then a hint line."""
        text = f"{source}:{self.offset}: {self.level}[{self.kind}]: {self.message}"
        return f"{text}\n  hint: {self.hint}" if self.hint else text


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame: number (u32, wraps), controller time in microseconds, and per camera a SAMPLE array
    in the order sent. Unseen samples have u = v = 0."""

    number: int
    time_us: int
    cameras: tuple[np.ndarray, ...]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Frame):
            return NotImplemented
        return (self.number, self.time_us, len(self.cameras)) == (
            other.number, other.time_us, len(other.cameras)) and all(
            np.array_equal(a, b) for a, b in zip(self.cameras, other.cameras, strict=True))

    @classmethod
    def from_codes(cls, number: int, time_us: int, codes: npt.ArrayLike, ids: npt.ArrayLike | None = None) -> Frame:
        """From camera codes (C, N, 2) with MISSING (-1) for unseen spots; ids default to 0..N-1."""
        grid = np.asarray(codes)
        which = np.arange(grid.shape[1]) if ids is None else np.asarray(ids)
        seen = (grid != MISSING).all(-1)
        return cls(number, time_us, tuple(samples(which, c[:, 0], c[:, 1], s) for c, s in zip(grid, seen, strict=True)))


def samples(ids: npt.ArrayLike, u: npt.ArrayLike, v: npt.ArrayLike, seen: npt.ArrayLike | None = None) -> np.ndarray:
    """One camera's samples as a SAMPLE array, range-checked before anything is narrowed."""
    i, uu, vv = (np.asarray(a, dtype=np.int64).reshape(-1) for a in (ids, u, v))
    ok = np.ones(len(i), bool) if seen is None else np.asarray(seen, bool).reshape(-1)
    if not len(i) == len(uu) == len(vv) == len(ok):
        raise ProtocolError("ids, u, v and seen must have one entry per sample")
    uu, vv = np.where(ok, uu, 0), np.where(ok, vv, 0)  # an unseen spot has no position to send
    for name, values, top in (("id", i, MAX_SAMPLES - 1), ("u", uu, MAX_CODE), ("v", vv, MAX_CODE)):
        if len(values) and (values.min() < 0 or values.max() > top):
            raise ProtocolError(f"{name} {int(values[(values < 0) | (values > top)][0])} is outside 0..{top}")
    out = np.zeros(len(i), SAMPLE)
    out["id"], out["u"], out["v"], out["seen"] = i, uu, vv, ok
    return out


def crc16(data: bytes | memoryview) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor; check 0x29B1).
    binascii.crc_hqx is this CRC when started at 0xFFFF, and it is C: faster than any table here."""
    return binascii.crc_hqx(data, 0xFFFF)


def encode_frame(frame: Frame) -> bytes:
    """The frame's bytes; ProtocolError for anything the wire cannot carry. Sample word:
    id | unseen << 7 | u << 8 | v << 20, little-endian u32."""
    cams = frame.cameras
    if not 1 <= len(cams) <= MAX_CAMERAS:
        raise ProtocolError(f"a frame has 1..{MAX_CAMERAS} cameras, not {len(cams)}")
    if not 0 <= frame.number < 1 << 32 or not 0 <= frame.time_us < 1 << 64:
        raise ProtocolError(f"frame number {frame.number} or time {frame.time_us}us does not fit u32 / u64")
    for c, cam in enumerate(cams):
        if not isinstance(cam, np.ndarray) or cam.dtype != SAMPLE or cam.ndim != 1 or len(cam) > MAX_SAMPLES:
            raise ProtocolError(f"camera {c}: samples must be a SAMPLE array of at most {MAX_SAMPLES} (see samples())")
    every = np.concatenate(cams)
    ids, u, v = (every[k].astype(np.uint32) for k in ("id", "u", "v"))
    unseen = ~every["seen"]
    bad = (ids >= MAX_SAMPLES) | (u > MAX_CODE) | (v > MAX_CODE) | (unseen & ((u | v) > 0))
    if bad.any():
        k = int(np.argmax(bad))
        c = int(np.searchsorted(np.cumsum([len(cam) for cam in cams]), k, "right"))
        raise ProtocolError(f"camera {c}: sample id {ids[k]} u {u[k]} v {v[k]} seen {not unseen[k]}: ids are "
                            f"0..{MAX_SAMPLES - 1}, u and v 0..{MAX_CODE}, and an unseen sample has u = v = 0")
    words = (ids | unseen.astype(np.uint32) << 7 | u << 8 | v << 20).astype("<u4")
    length = HEADER + len(cams) + 4 * len(words) + 2
    body = b"".join([SYNC, _HEAD.pack(VERSION, length, len(cams), frame.number, frame.time_us),
                     bytes(len(cam) for cam in cams), words.tobytes()])
    return body + crc16(body).to_bytes(2, "big")
