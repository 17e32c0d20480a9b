"""The `.mtake` raw take: an append-only file of the tracker's frames as they arrived (docs/recording.md).

A recorder can die at any moment (SIGKILL, power, a pulled cable), so the file is a header and then
records that each carry their own length and CRC-32: a reader keeps every whole record and stops
cleanly at the first torn or damaged one. Frames are stored as the exact wire bytes the decoder
validated, so nothing is re-encoded and `decode_all` reads them back bit for bit.
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple

from marionette_lang.core.inputs import InputError, open_input
from marionette_lang.tracking.wire.decode import FrameBatch, decode_all
from marionette_lang.tracking.wire.protocol import DecodeEvent, EventKind

MAGIC = b"MTAKE\r\n\x1a"  # the \r\n and ^Z catch a file mangled by text-mode copies, as PNG's magic does
VERSION = 1
FRAMES, EVENT, NOTE = 1, 2, 3  # record types: raw frames, a DecodeEvent, a recorder note (JSON)
MAX_RECORD = 1 << 24  # a larger length is damage, not data: refused before anything is allocated
MAX_HEADER = 1 << 20  # the header's JSON, likewise
MAX_TAKE_BYTES = 1 << 34  # 16 GiB, hours of a suit at 120 Hz: a larger file is not a recording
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
    good record (a torn tail from a crash is cut off), so a restarted recorder carries on in it.
    With `sync_thread` the syncs run on a thread of their own: the recorder's, whose next read must
    not wait on a slow disk (one fsync took 150 ms on the shared development machine)."""

    def __init__(self, path: Path | str, header: dict[str, Any] | None = None, sync_thread: bool = False) -> None:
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
        self._syncer = _Syncer(self._fd) if sync_thread else None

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
            if self._syncer is not None:
                self._syncer.request()
            else:
                os.fsync(self._fd)
        self._unsynced = 0

    def close(self) -> None:
        if self._fd >= 0:
            if self._syncer is not None:
                self._syncer.stop()
                self._syncer, self._unsynced = None, 1  # the last sync is the caller's, whatever the thread did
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


class _Syncer:
    """os.fsync of one descriptor on a thread of its own, when asked (fsync releases the GIL). A
    failed sync is raised on the next request or at the stop, on the caller's thread."""

    def __init__(self, fd: int) -> None:
        self.fd, self.due, self.done = fd, threading.Event(), False
        self.error: OSError | None = None
        self.thread = threading.Thread(target=self._run, name="mtake-sync", daemon=True)
        self.thread.start()

    def request(self) -> None:
        self._raise()
        self.due.set()

    def stop(self) -> None:
        self.done = True
        self.due.set()
        self.thread.join()
        self._raise()

    def _raise(self) -> None:
        if self.error is not None:
            error, self.error = self.error, None
            raise error

    def _run(self) -> None:
        while True:
            self.due.wait()
            self.due.clear()
            if self.done:
                return
            try:
                os.fsync(self.fd)
            except OSError as exc:
                self.error = exc


def read_mtake(path: Path | str) -> MtakeContents:
    """Header, frames, events and notes; stops at the first incomplete or damaged record and says so.
    Only a damaged header is an error (MtakeError): a damaged record is what a crash leaves. A record
    whose CRC holds but whose contents are not what this module writes (bad JSON, a missing field,
    an unknown event kind) was not made by a recorder, so it is an MtakeError too.

    The file is read record by record (a regular file, links followed, of at most MAX_TAKE_BYTES:
    core.inputs), never whole, so a huge or sparse file costs only what its good records hold."""
    where = str(path)
    try:
        handle = open_input(path, MAX_TAKE_BYTES)
    except InputError as exc:
        raise MtakeError(f"{where}: cannot read the take ({exc.reason})") from None
    with handle:
        try:
            return _read(handle, where)
        except OSError as exc:
            raise MtakeError(f"{where}: cannot read the take ({exc.strerror or exc})") from None


def _read(handle: BinaryIO, where: str) -> MtakeContents:
    head = handle.read(_HEAD.size)
    if len(head) < _HEAD.size or head[:8] != MAGIC:
        raise MtakeError(f"{where}: not a .mtake file (no '{MAGIC[:5].decode()}' magic)")
    _, version, size = _HEAD.unpack(head)
    if version != VERSION:
        raise MtakeError(f"{where}: .mtake version {version} is not supported (this is version {VERSION})")
    if size > MAX_HEADER:
        raise MtakeError(f"{where}: the take's header claims {size:,} bytes: damaged")
    rest = handle.read(size + 4)
    text = rest[:size]
    if len(rest) < size + 4 or struct.unpack_from("<I", rest, size)[0] != zlib.crc32(text):
        raise MtakeError(f"{where}: the take's header is cut short or damaged")
    header = _header(_json(text, where, "the take's header"), where)
    at, records, problem = _HEAD.size + size + 4, 0, ""
    chunks: list[bytes] = []
    events: list[DecodeEvent] = []
    notes: list[dict[str, Any]] = []
    while True:
        first = handle.read(_LEAD.size + 4)  # the smallest record: a lead and a CRC
        if not first:
            break
        if len(first) < _LEAD.size + 4:
            problem = f"the last {len(first)} bytes are a record cut short"
            break
        length, kind = _LEAD.unpack_from(first)
        if not 1 <= length <= MAX_RECORD:
            problem = f"the record at byte {at} claims {length} bytes: damaged"
            break
        record = first + handle.read(length - 1)
        if len(record) < length + 8:
            problem = f"the record at byte {at} is cut short ({len(record)} of {length + 8} bytes)"
            break
        payload = record[_LEAD.size:-4]
        if struct.unpack_from("<I", record, len(record) - 4)[0] != zlib.crc32(payload, zlib.crc32(record[:5])):
            problem = f"the record at byte {at} fails its CRC-32: damaged"
            break
        if kind == FRAMES:
            chunks.append(payload)
        elif kind == EVENT:
            events.append(_event(_json(payload, where, f"the event record at byte {at}"), where, at))
        elif kind == NOTE:
            notes.append(_note(_json(payload, where, f"the note record at byte {at}"), where, at))
        else:
            problem = f"the record at byte {at} has unknown type {kind}"
            break
        at, records = at + length + 8, records + 1
    total = max(os.fstat(handle.fileno()).st_size, at)
    raw = b"".join(chunks)
    batch, found = decode_all(raw)
    trouble = [e for e in found if e.kind in _DAMAGE]  # lost and repeated numbers are the stream's, not damage
    if trouble and not problem:  # cannot happen for a file this module wrote: each chunk was validated
        problem = f"stored frames do not decode cleanly: {trouble[0].message}"
    return MtakeContents(header, batch, events, notes, ReadReport(records, len(batch), at, total - at, problem), raw)


def _json(data: bytes, where: str, what: str) -> dict[str, Any]:
    """A JSON object as this module writes them; MtakeError naming `what` otherwise."""
    try:
        value = json.loads(data)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        raise MtakeError(f"{where}: {what} is not valid JSON ({exc})") from None
    if not isinstance(value, dict):
        raise MtakeError(f"{where}: {what} is not a JSON object")
    return value


# The fields each JSON record kind is written with, and their types: a stored field of another type
# (a list where a number was written, a number where text was) was not written by a recorder, and
# would otherwise fail far from here (an unhashable kind, float() of a list). Fields not listed are a
# caller's own (a header's extras, a note's details) and are kept as they are.
_NUMBER = (int, float)
_HEADER_FIELDS: dict[str, type | tuple[type, ...]] = {
    "format": str, "created": str, "port": str, "baud": int, "tracker": str, "start_time": _NUMBER,
    "scene_file": str, "scene": str, "figure": str, "rate": _NUMBER,
    "sync": dict,  # the take's place in its scene; its fields are read by tracking.wire.sync
}
_NOTE_FIELDS: dict[str, type | tuple[type, ...]] = {
    "what": str, "time": _NUMBER, "at_byte": int, "message": str, "after_seconds": _NUMBER, "stats": dict,
    "reconnects": int, "samples": int, "unseen": int,
}
_NOTE_NEEDS = ("what", "time")  # what write_note always writes
_EVENT_FIELDS: dict[str, type | tuple[type, ...]] = {
    "kind": str, "offset": int, "frame_number": (int, type(None)), "count": int, "message": str, "hint": str,
}


def _shown(value: Any) -> str:
    """A stored value in a message: short, and never repr() of a nested container (which can be
    hundreds of levels deep, so repr could itself recurse too far) or of a megabyte of text."""
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return "a list"
    if value is None:
        return "null"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _typed(record: dict[str, Any], fields: dict[str, type | tuple[type, ...]], what: str) -> None:
    """Each listed field present in `record` has its type (a bool is not a number; a float is finite)."""
    for name, kind in fields.items():
        if name not in record:
            continue
        value = record[name]
        if not isinstance(value, kind) or isinstance(value, bool) or (
                isinstance(value, float) and not math.isfinite(value)):
            raise MtakeError(f"{what}: '{name}' is {_shown(value)}, of the wrong type")


def _header(header: dict[str, Any], where: str) -> dict[str, Any]:
    """The take's header, its known fields of the types MtakeWriter and the recorder write."""
    _typed(header, _HEADER_FIELDS, f"{where}: the take's header")
    if header.get("rate", 0) < 0:
        raise MtakeError(f"{where}: the take's header: 'rate' is {_shown(header['rate'])}, below 0")
    return header


def _note(note: dict[str, Any], where: str, at: int) -> dict[str, Any]:
    """A stored recorder note: `what` and `time` as write_note writes them, its details typed."""
    what = f"{where}: the note record at byte {at}"
    for name in _NOTE_NEEDS:
        if name not in note:
            raise MtakeError(f"{what} has no '{name}'")
    _typed(note, _NOTE_FIELDS, what)
    return note


def _event(e: dict[str, Any], where: str, at: int) -> DecodeEvent:
    """A stored DecodeEvent, with each field of the type event_json wrote."""
    what = f"{where}: the event record at byte {at}"
    for name in _EVENT_FIELDS:
        if name not in e:
            raise MtakeError(f"{what} has no '{name}'")
    _typed(e, _EVENT_FIELDS, what)
    kinds = {k.value: k for k in EventKind}
    if e["kind"] not in kinds:
        raise MtakeError(f"{what} has an unknown event kind {_shown(e['kind'])} (known: {', '.join(map(str, kinds))})")
    return DecodeEvent(kinds[e["kind"]], e["offset"], e["frame_number"], e["count"], e["message"], e["hint"])
