"""Decoding the tracker's byte stream: resync after garbage, CRC checks, lost and repeated frames.

The live `Decoder` runs `protocol_scan`'s vectorised scan over what has arrived, keeps a partial
frame for the next feed, and turns what the scan found into events and running totals;
`decode_all` does the same for a whole buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.tracking.wire.protocol import (
    BAUD,
    HEADER,
    HINT_AFTER,
    SYNC,
    VERSION,
    DecodeEvent,
    EventKind,
    Frame,
)
from marionette_lang.tracking.wire.scan import (
    _BAD_CRC,
    _CUT,
    _NO_FRAMES,
    _OTHER,
    _VALID,
    MIN_FRAME,
    FrameBatch,
    _scan,
    _unpack,
)


@dataclass(frozen=True)
class DecodeStats:
    """Running totals since the decoder was made: what a recorder shows on its status line."""

    frames: int = 0
    bytes: int = 0
    garbage_bytes: int = 0
    crc_errors: int = 0
    truncated: int = 0
    wrong_version: int = 0
    lost_frames: int = 0
    duplicates: int = 0
    rewinds: int = 0
    time_backwards: int = 0
    baud_hints: int = 0


_TOTAL = {EventKind.GARBAGE: "garbage_bytes", EventKind.CRC: "crc_errors", EventKind.TRUNCATED: "truncated",
          EventKind.VERSION: "wrong_version", EventKind.LOST: "lost_frames", EventKind.DUPLICATE: "duplicates",
          EventKind.REWIND: "rewinds", EventKind.TIME: "time_backwards", EventKind.BAUD: "baud_hints"}
_Row = tuple[int, int, int, int, int, int, int, int]  # pos, status, length, number, time, version, sent, computed


class Decoder:
    """Frames from a byte stream fed in pieces of any size; a partial frame waits for the next feed.

    Events are decided by byte position only, so feeding one byte at a time gives the same frames
    and the same events, in the same order, as one `decode_all` of the whole stream."""

    def __init__(self, baud: int = BAUD, hint_after: int = HINT_AFTER) -> None:
        self.baud, self.hint_after = baud, hint_after
        self._tail, self._base, self._horizon, self._need = b"", 0, 0, 0
        self._good_end = self._explained = self._printable = 0  # the run of bytes since the last good frame
        self._hinted = False
        self._pending: _Row | None = None  # a failed frame, dropped once we know why
        self._last: tuple[int, int] | None = None  # number and time of the last valid frame
        self._events: list[DecodeEvent] = []
        self._totals = {name: 0 for name in DecodeStats.__dataclass_fields__}

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        return self.feed_batch(data).frames()

    def feed_batch(self, data: bytes | bytearray | memoryview) -> FrameBatch:
        return self._process(data, final=False)

    def close(self) -> list[Frame]:
        """The stream has ended: judge what was waiting (a frame cut off at the end is `truncated`)."""
        return self.close_batch().frames()

    def close_batch(self) -> FrameBatch:
        return self._process(b"", final=True)

    def holding(self) -> bool:
        """Whether a whole, valid frame waits behind a version 1 header still arriving. Line noise
        cannot make such a header (its length must agree with its camera and sample counts); a
        crafted one can, and claims up to 4,124 bytes: the recorder `cut`s it when the line goes quiet."""
        if self._need <= len(self._tail) or len(self._tail) < 2 * HEADER:  # nothing waits, or no room behind it
            return False
        rest = np.frombuffer(self._tail, np.uint8)[1:]
        items = _scan(rest, True)[0]
        return bool((items["status"] == _VALID).any())

    def cut(self) -> FrameBatch:
        """The line went quiet inside a frame: judge what waits as if the stream ended here (the frame
        is `truncated`, what waited behind it comes out) and carry on with the next bytes."""
        return self._process(b"", final=True)

    def pop_events(self) -> list[DecodeEvent]:
        events, self._events = self._events, []
        return events

    @property
    def stats(self) -> DecodeStats:
        return DecodeStats(**self._totals)

    def _process(self, data: bytes | bytearray | memoryview, final: bool) -> FrameBatch:
        self._totals["bytes"] += len(data)
        if not final and len(self._tail) + len(data) < self._need:  # what waits is still incomplete ...
            edge = self._tail[-1:]
            if (at := (edge + bytes(data)).find(SYNC)) >= 0:  # ... but a frame may start in what arrived
                self._need = min(self._need, len(self._tail) - len(edge) + at + MIN_FRAME)
            if len(self._tail) + len(data) < self._need:
                self._tail += data
                return _NO_FRAMES
        b = np.frombuffer(self._tail + data if self._tail else data, np.uint8)
        items, resolved, self._need = _scan(b, final)
        batch = _unpack(b, items, self._base)
        self._walk(items, b, resolved, final)
        self._tail, self._base = bytes(b[resolved:]), self._base + resolved
        self._totals["frames"] += len(batch)
        return batch

    def _walk(self, it: dict[str, np.ndarray], b: np.ndarray, resolved: int, final: bool) -> None:
        """Events for the scanned candidates. A frame right after a good one, numbered and timed in
        order, needs no look (`clean`): only the others go through the Python loop."""
        pos, n, num, t = it["pos"] + self._base, it["length"], it["number"], it["time_us"]
        valid = it["status"] == _VALID
        clean = np.zeros(len(pos), bool)
        clean[1:] = valid[1:] & valid[:-1] & (pos[1:] == (pos + n)[:-1]) & (
            (num[1:] - num[:-1]) % (1 << 32) == 1) & (t[1:] >= t[:-1])
        rows: list[_Row] = list(zip(*(a.tolist() for a in (pos, it["status"], n, num, t, it["version"], it["sent"],
                                                           it["computed"])), strict=True))
        for i in np.flatnonzero(~clean).tolist():
            if i and clean[i - 1]:
                self._good_frame(rows[i - 1])
            self._item(rows[i], b)
        if len(rows) and clean[-1]:
            self._good_frame(rows[-1])
        self._advance(self._base + resolved, b)
        if final:
            self._finish(self._base + resolved)

    def _item(self, row: _Row, b: np.ndarray) -> None:
        p, status, n, num, t, version = row[:6]
        self._advance(p, b)
        if self._pending is not None:  # a sane header inside the failed frame: it was cut short
            s, length, pnum = self._pending[0], self._pending[2], self._pending[3]
            self._drop(EventKind.TRUNCATED, p - s, f"{_name(pnum)} at byte {s} was cut short after {p - s} "
                       f"of {length} bytes by the next frame; dropped")
        if status in (_BAD_CRC, _CUT):
            self._pending = row
            return
        if (gap := p - self._good_end - self._explained) > 0:
            self._emit(EventKind.GARBAGE, self._good_end, None, gap,
                       f"skipped {gap} bytes that are not part of any frame, before the frame at byte {p}")
        if status == _OTHER:
            self._emit(EventKind.VERSION, p, None, n, f"the frame at byte {p} is protocol version {version}; "
                       f"this decoder reads version {VERSION} (frame skipped)",
                       f"set the controller to protocol version {VERSION}, or update marionette_lang")
        else:
            self._continuity(p, num, t)
        self._good_frame(row) if status == _VALID else self._run_from(p + n)

    def _good_frame(self, row: _Row) -> None:
        self._run_from(row[0] + row[2])
        self._last = (row[3], row[4])

    def _run_from(self, end: int) -> None:
        """A good frame (or the end of the stream) ends here: a new run of unexplained bytes starts."""
        self._good_end = self._horizon = end
        self._explained = self._printable = 0
        self._hinted = False

    def _continuity(self, p: int, num: int, t: int) -> None:
        if self._last is None:
            return
        last, last_t = self._last
        d = (num - last) % (1 << 32)
        if d == 0:
            self._emit(EventKind.DUPLICATE, p, num, 1, f"frame {num} arrived again (both copies are returned)")
        elif d >= 1 << 31:
            self._emit(EventKind.REWIND, p, num, 1, f"the frame number went back from {last} to {num}",
                       "the controller restarted, or its frame counter is faulty")
        elif d > 1:
            after, before = (last + 1) % (1 << 32), (num - 1) % (1 << 32)
            lost = f"frame {after} lost (1 frame)" if d == 2 else f"frames {after}..{before} lost ({d - 1} frames)"
            self._emit(EventKind.LOST, p, num, d - 1, f"{lost} before frame {num}")
        if t < last_t:
            self._emit(EventKind.TIME, p, num, 1, f"the timestamp went back from {last_t}us to {t}us at frame {num}")

    def _advance(self, h: int, b: np.ndarray) -> None:
        """Move the horizon to byte h: a failed frame whose span it passes is a CRC error, and a run
        of hint_after bytes with no good frame earns the baud hint, in the order they happen."""
        lo, hi = max(self._horizon, self._good_end), min(h, self._good_end + self.hint_after)
        if hi > lo:
            chunk = b[lo - self._base:hi - self._base]
            self._printable += int(np.count_nonzero(((chunk >= 0x20) & (chunk < 0x7F)) | (chunk == 10) | (chunk == 13)))
        due = []
        if self._pending is not None and self._pending[1] == _BAD_CRC and self._pending[0] + self._pending[2] <= h:
            due.append((self._pending[0] + self._pending[2], 0))
        if not self._hinted and self._good_end + self.hint_after <= h:
            due.append((self._good_end + self.hint_after, 1))
        for _, which in sorted(due):
            if which == 0:
                assert self._pending is not None
                s, _, length, pnum, _, _, sent, computed = self._pending
                self._drop(EventKind.CRC, length, f"{_name(pnum)} at byte {s} failed its CRC check (sent "
                           f"0x{sent:04X}, computed 0x{computed:04X}); dropped",
                           f"an occasional CRC error is line noise; frequent ones mean a bad cable or ground, or a "
                           f"baud rate slightly off {self.baud}")
            else:
                self._hinted = True
                text = self._printable >= 0.9 * self.hint_after
                self._emit(EventKind.BAUD, self._good_end, None, self.hint_after, f"no valid frame in "
                           f"{self.hint_after} bytes: check the baud rate (expected {self.baud})",
                           "these bytes look like text: is the controller sending the text form?" if text else
                           f"at a wrong baud rate every byte is misread, so no sync word or CRC survives: set the "
                           f"port to {self.baud} baud, 8N1")
        self._horizon = h

    def _finish(self, end: int) -> None:
        if self._pending is not None:  # only a frame the stream ended inside can still wait
            s, _, length, pnum = self._pending[:4]
            of = f" of {length}" if end - s >= 5 else ""
            self._drop(EventKind.TRUNCATED, end - s, f"the stream ended {end - s}{of} bytes into {_name(pnum)} "
                       f"at byte {s}; dropped")
        if (gap := end - self._good_end - self._explained) > 0:
            self._emit(EventKind.GARBAGE, self._good_end, None, gap,
                       f"skipped {gap} bytes that are not part of any frame, at the end of the stream")
        self._run_from(end)

    def _drop(self, kind: EventKind, count: int, message: str, hint: str = "") -> None:
        assert self._pending is not None
        self._emit(kind, self._pending[0], self._pending[3] if self._pending[3] >= 0 else None, count, message, hint)
        self._explained += count
        self._pending = None

    def _emit(self, kind: EventKind, offset: int, number: int | None, count: int, message: str, hint: str = "") -> None:
        self._events.append(DecodeEvent(kind, offset, number, count, message, hint))
        self._totals[_TOTAL[kind]] += count if kind in (EventKind.GARBAGE, EventKind.LOST) else 1


def _name(number: int) -> str:
    return f"frame {number}" if number >= 0 else "a frame"


def decode_all(buffer: bytes | bytearray | memoryview, baud: int = BAUD,
               hint_after: int = HINT_AFTER) -> tuple[FrameBatch, list[DecodeEvent]]:
    """Every frame in a whole recording at once, and what went wrong on the way."""
    decoder = Decoder(baud, hint_after)
    return decoder._process(buffer, final=True), decoder.pop_events()
