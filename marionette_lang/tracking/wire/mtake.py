"""The `.mtake` raw take: an append-only file of the tracker's frames as they arrived (docs/recording.md).

A recorder can die at any moment (SIGKILL, power, a pulled cable), so the file is a header and then
records that each carry their own length and CRC-32: a reader keeps every whole record and stops
cleanly at the first torn or damaged one. Frames are stored as the exact wire bytes the decoder
validated, so nothing is re-encoded and `decode_all` reads them back bit for bit.
"""

from __future__ import annotations

import json
import os
import struct
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, NamedTuple

from marionette_lang.tracking.wire.decode import FrameBatch, decode_all
from marionette_lang.tracking.wire.protocol import DecodeEvent, EventKind

MAGIC = b"MTAKE\r\n\x1a"  # the \r\n and ^Z catch a file mangled by text-mode copies, as PNG's magic does
VERSION = 1
FRAMES, EVENT, NOTE = 1, 2, 3  # record types: raw frames, a DecodeEvent, a recorder note (JSON)
MAX_RECORD = 1 << 24  # a larger length is damage, not data: refused before anything is allocated
BATCH_RECORDS = 32  # fsync after this many records ...
BATCH_SECONDS = 0.05  # ... or this long after the oldest unflushed one, whichever comes first
_DAMAGE = {EventKind.GARBAGE, EventKind.CRC, EventKind.TRUNCATED, EventKind.VERSION, EventKind.BAUD}
_LEAD = struct.Struct("<IB")  # record length (type byte + payload), type
_HEAD = struct.Struct("<8sHI")  # magic, version, header JSON length


class MtakeError(ValueError):
    """A file that is not a readable take (bad magic, version or header); names the file."""


@dataclass(frozen=True)
class ReadReport:
    """What read_mtake kept and what it ignored: a crash leaves a torn last record, reported here."""

    records: int
    frames: int
    good_bytes: int  # header and whole records: where a writer appends
    ignored_bytes: int  # after the last good record
    problem: str = ""  # why reading stopped early ("" when the file ended on a record boundary)


class MtakeContents(NamedTuple):
    header: dict[str, Any]
    frames: FrameBatch
    events: list[DecodeEvent]
    notes: list[dict[str, Any]]  # the recorder's own notes: disconnects, reconnects, the final stats
    report: ReadReport
    raw: bytes  # the stored frames' wire bytes, concatenated as received


def _record(kind: int, payload: bytes) -> bytes:
    lead = _LEAD.pack(len(payload) + 1, kind)
    return lead + payload + struct.pack("<I", zlib.crc32(payload, zlib.crc32(lead)))


def event_json(event: DecodeEvent) -> bytes:
    return json.dumps({**asdict(event), "kind": event.kind.value}, separators=(",", ":")).encode()


class MtakeWriter:
    """Appends records. Each goes to the OS at once (one os.write), so SIGKILL loses nothing the
    recorder had; os.fsync, which only a power cut needs, runs every 32 records or 50 ms after the
    oldest unsynced one: at 120 Hz a read brings a frame or two, so that is ~20 syncs a second, cheap
    on any disk, and a power cut loses at most 50 ms. An existing take is reopened after its last
    good record (a torn tail from a crash is cut off), so a restarted recorder carries on in it."""

    def __init__(self, path: Path | str, header: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        self._unsynced, self._since = 0, 0.0
        if self.path.exists() and self.path.stat().st_size > 0:
            report = read_mtake(self.path).report
            self._fd = os.open(self.path, os.O_WRONLY)
            os.ftruncate(self._fd, report.good_bytes)
            os.lseek(self._fd, 0, os.SEEK_END)
        else:
            info = {"format": "marionette-mtake", "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                    **(header or {})}
            text = json.dumps(info, sort_keys=True).encode()
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
            self._write(_HEAD.pack(MAGIC, VERSION, len(text)) + text + struct.pack("<I", zlib.crc32(text)))
            os.fsync(self._fd)

    def write_frames(self, frames: bytes | list[bytes]) -> None:
        """Validated wire frames, concatenated (frames are self-delimiting: one record per batch)."""
        data = frames if isinstance(frames, bytes) else b"".join(frames)
        if data:
            self._add(FRAMES, data)

    def write_event(self, event: DecodeEvent) -> None:
        self._add(EVENT, event_json(event))

    def write_note(self, what: str, **fields: Any) -> None:
        self._add(NOTE, json.dumps({"what": what, "time": time.time(), **fields}, separators=(",", ":")).encode())

    def tick(self) -> None:
        """Sync if the oldest unsynced record is due: call this when a read brings nothing."""
        if self._unsynced and time.monotonic() - self._since >= BATCH_SECONDS:
            self.flush()

    def flush(self) -> None:
        if self._unsynced:
            os.fsync(self._fd)
        self._unsynced = 0

    def close(self) -> None:
        if self._fd >= 0:
            self.flush()
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> MtakeWriter:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def _add(self, kind: int, payload: bytes) -> None:
        if not self._unsynced:
            self._since = time.monotonic()
        self._write(_record(kind, payload))
        self._unsynced += 1
        if self._unsynced >= BATCH_RECORDS or time.monotonic() - self._since >= BATCH_SECONDS:
            self.flush()

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]


def read_mtake(path: Path | str) -> MtakeContents:
    """Header, frames, events and notes; stops at the first incomplete or damaged record and says so.
    Only a damaged header is an error (MtakeError): a damaged record is what a crash leaves."""
    where = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MtakeError(f"{where}: cannot read the take ({exc.strerror or exc})") from None
    if len(data) < _HEAD.size or data[:8] != MAGIC:
        raise MtakeError(f"{where}: not a .mtake file (no '{MAGIC[:5].decode()}' magic)")
    _, version, size = _HEAD.unpack_from(data)
    if version != VERSION:
        raise MtakeError(f"{where}: .mtake version {version} is not supported (this is version {VERSION})")
    end = _HEAD.size + size + 4
    text = data[_HEAD.size:_HEAD.size + size]
    if len(data) < end or struct.unpack_from("<I", data, end - 4)[0] != zlib.crc32(text):
        raise MtakeError(f"{where}: the take's header is cut short or damaged")
    header = json.loads(text)
    at, records, problem = end, 0, ""
    chunks: list[bytes] = []
    events: list[DecodeEvent] = []
    notes: list[dict[str, Any]] = []
    while at < len(data):
        if len(data) - at < _LEAD.size + 4:
            problem = f"the last {len(data) - at} bytes are a record cut short"
            break
        length, kind = _LEAD.unpack_from(data, at)
        stop = at + 4 + length + 4
        if not 1 <= length <= MAX_RECORD:
            problem = f"the record at byte {at} claims {length} bytes: damaged"
            break
        if stop > len(data):
            problem = f"the record at byte {at} is cut short ({len(data) - at} of {stop - at} bytes)"
            break
        payload = data[at + 5:stop - 4]
        if struct.unpack_from("<I", data, stop - 4)[0] != zlib.crc32(payload, zlib.crc32(data[at:at + 5])):
            problem = f"the record at byte {at} fails its CRC-32: damaged"
            break
        if kind == FRAMES:
            chunks.append(payload)
        elif kind == EVENT:
            e = json.loads(payload)
            events.append(DecodeEvent(EventKind(e["kind"]), e["offset"], e["frame_number"], e["count"],
                                      e["message"], e["hint"]))
        elif kind == NOTE:
            notes.append(json.loads(payload))
        else:
            problem = f"the record at byte {at} has unknown type {kind}"
            break
        at, records = stop, records + 1
    raw = b"".join(chunks)
    batch, found = decode_all(raw)
    trouble = [e for e in found if e.kind in _DAMAGE]  # lost and repeated numbers are the stream's, not damage
    if trouble and not problem:  # cannot happen for a file this module wrote: each chunk was validated
        problem = f"stored frames do not decode cleanly: {trouble[0].message}"
    return MtakeContents(header, batch, events, notes, ReadReport(records, len(batch), at, len(data) - at, problem),
                         raw)
