"""The recorder: the tracker's stream from a serial port into an append-only `.mtake` take
(`record_cli` is the `marionette record` command around it).

The recorder must never be the reason a frame is lost: it keeps every frame the decoder validates
(as the exact bytes received), writes what went wrong as events beside them, and when the port
disappears (a USB adapter unplugged, a TCP bridge restarted) it waits for it and carries on in the
same take, with one decoder, so a frame cut by the outage is reported and the gap shows as lost.
"""

from __future__ import annotations

import fcntl
import select
import struct
import sys
import termios
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np
import serial

from marionette_lang.tracking.wire.decode import Decoder, DecodeStats, FrameBatch
from marionette_lang.tracking.wire.mtake import MtakeError, MtakeWriter
from marionette_lang.tracking.wire.protocol import BAUD, HEADER, MAX_FRAME, SYNC, DecodeEvent, crc16, encode_frame

READ_SIZE = 4096  # at most 44 ms of line at 921,600 baud; the timeout returns a short read sooner
READ_TIMEOUT = 0.02  # seconds: how late a frame may be written, and how often `stop` is looked at
RETRY = 0.2  # seconds between attempts to reopen a vanished port
STATUS_EVERY = 0.25  # seconds between status lines on a terminal (1 s in a log)
EVENTS_SHOWN = 10  # events printed per status interval; the rest are in the take only

OnFrames = Callable[[FrameBatch, list[DecodeEvent]], None]


class Live(Protocol):
    """What the recorder shows of a live solve (tracking.live_take.LiveTake): a part of the status line,
    and lines to print once."""

    def status(self) -> str: ...

    def messages(self) -> list[str]: ...


class RecordError(Exception):
    """The recording cannot start (port or output); the message says which and why."""


@dataclass(frozen=True)
class RecordSummary:
    stats: DecodeStats
    reconnects: int
    samples: int
    unseen: int

    @property
    def occluded(self) -> float:
        return self.unseen / self.samples if self.samples else 0.0


class _Stream:
    """The last bytes fed to the decoder, so each valid frame is stored as the slice that arrived.
    After a feed no frame can start more than MAX_FRAME bytes before the end, so that is all we keep."""

    def __init__(self) -> None:
        self.data, self.base = bytearray(), 0

    def feed(self, chunk: bytes) -> None:
        self.data += chunk
        if (extra := len(self.data) - 2 * MAX_FRAME) > 0:
            del self.data[:extra]
            self.base += extra

    def raw(self, batch: FrameBatch) -> bytes:
        out = []
        for i, off in enumerate(batch.offset.tolist()):
            n = HEADER + int(batch.cameras[i]) + 4 * int(batch.counts[i].sum()) + 2
            piece = bytes(self.data[off - self.base:off - self.base + n]) if off >= self.base else b""
            if len(piece) != n or piece[:2] != SYNC or crc16(piece) != 0:  # not reachable; re-encoding is exact
                piece = encode_frame(batch.frame(i))
            out.append(piece)
        return b"".join(out)


class _Status:
    """One line of rate, totals and occlusion, redrawn in place on a terminal, plain lines otherwise."""

    def __init__(self, stream: TextIO | None, source: str, live: Live | None = None) -> None:
        self.stream, self.source, self.live = stream, source, live
        self.tty = bool(stream is not None and stream.isatty())
        self.every = STATUS_EVERY if self.tty else 1.0
        self.last, self.frames_then, self.shown, self.hidden, self.drawn = time.monotonic(), 0, 0, 0, False

    def say(self, text: str) -> None:
        if self.stream is None:
            return
        if self.drawn:
            self.stream.write("\r\x1b[K")
            self.drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()

    def event(self, event: DecodeEvent) -> None:
        if self.shown < EVENTS_SHOWN:
            self.shown += 1
            self.say(event.render(self.source))
        else:
            self.hidden += 1

    def update(self, stats: DecodeStats, unseen: int, samples: int, state: str, force: bool = False) -> None:
        now = time.monotonic()
        if self.stream is None or (now - self.last < self.every and not force):
            return
        rate = (stats.frames - self.frames_then) / max(now - self.last, 1e-6)
        share = 100.0 * unseen / samples if samples else 0.0
        more = f", {self.hidden} more events in the take" if self.hidden else ""
        live = f", {self.live.status()}" if self.live is not None else ""
        line = (f"record {self.source}: {rate:.1f} Hz, {stats.frames} frames, {stats.lost_frames} lost, "
                f"{stats.crc_errors + stats.truncated + stats.wrong_version} corrupt, {share:.1f}% occluded{live}, "
                f"{state}{more}")
        if self.tty:
            self.stream.write("\r\x1b[K" + line)
            self.drawn = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()
        self.last, self.frames_then, self.shown, self.hidden = now, stats.frames, 0, 0


def _read(port: serial.SerialBase) -> bytes:
    """Up to READ_SIZE bytes, waiting at most READ_TIMEOUT. pyserial's read() loops until it has `size`
    bytes and throws away what it has if the port fails meanwhile (the last bytes before a cable is
    pulled), so ask only for what is waiting (FIONREAD, exact for ttys and sockets): a failing call
    then holds nothing."""
    try:
        fd = port.fileno()
    except (AttributeError, NotImplementedError, OSError, serial.SerialException):
        return port.read(max(1, min(port.in_waiting, READ_SIZE)))  # loop://, rfc2217://: no descriptor
    if not select.select([fd], [], [], READ_TIMEOUT)[0]:
        return b""
    waiting = struct.unpack("I", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]
    return port.read(min(waiting, READ_SIZE) or 1)  # readable with nothing waiting: the port is closing


def _open(url: str, baud: int) -> serial.SerialBase:
    return serial.serial_for_url(url, baudrate=baud, timeout=READ_TIMEOUT)


def record(port_url: str, out: Path | str, tracker_name: str = "", baud: int = BAUD, reconnect: bool = True,
           stop: threading.Event | Callable[[], bool] | None = None, on_frames: OnFrames | None = None,
           status: TextIO | None = sys.stderr, header: dict[str, Any] | None = None,
           live: Live | None = None) -> RecordSummary:
    """Record until `stop` is set (or returns True), or the port fails with reconnect=False.
    `on_frames(batch, events)` is called after each read that decoded something, once the frames are
    written: the live pipeline's hook. If it raises, that is printed once and recording goes on."""
    stopped: Callable[[], bool] = (stop.is_set if isinstance(stop, threading.Event) else stop) or (lambda: False)
    port: serial.SerialBase | None = None
    try:
        port = _open(port_url, baud)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise RecordError(f"cannot open the port `{port_url}`: {exc}") from None
    info = {"port": port_url, "baud": baud, "tracker": tracker_name, "start_time": time.time(), **(header or {})}
    try:
        writer = MtakeWriter(out, info, sync_thread=True)  # a slow fsync must not delay the next read
    except (OSError, MtakeError) as exc:
        port.close()
        raise RecordError(f"cannot write the take `{out}`: {exc}") from None
    decoder, kept, show = Decoder(baud=baud), _Stream(), _Status(status, port_url, live)
    reconnects = samples = unseen = 0
    hook_failed = False

    def take_in(batch: FrameBatch, events: list[DecodeEvent]) -> None:
        nonlocal samples, unseen, hook_failed
        if len(batch):
            writer.write_frames(kept.raw(batch))
            samples += len(batch.samples)
            unseen += int(np.count_nonzero(~batch.samples["seen"]))
        for event in events:
            writer.write_event(event)
            show.event(event)
        if on_frames is not None and (len(batch) or events):
            try:
                on_frames(batch, events)
            except Exception as exc:  # the take is written already; a failing hook must not end it
                if not hook_failed:
                    show.say(f"{port_url}: the frame hook failed ({type(exc).__name__}: {exc}); recording on")
                hook_failed = True
        for text in live.messages() if live is not None else ():
            show.say(f"{port_url}: {text}")

    try:
        while not stopped():
            assert port is not None
            try:
                chunk = _read(port)
            except (serial.SerialException, OSError) as exc:
                port.close()
                writer.write_note("disconnected", at_byte=decoder.stats.bytes, message=str(exc))
                writer.flush()
                wait = "; waiting for it to return" if reconnect else ""
                show.say(f"{port_url}: the port went away ({exc}){wait}")
                if not reconnect:
                    break
                began, port = time.monotonic(), None
                while port is None and not stopped():
                    time.sleep(RETRY)
                    try:
                        port = _open(port_url, baud)
                    except (serial.SerialException, OSError):
                        show.update(decoder.stats, unseen, samples, "waiting for the port")
                if port is None:
                    break
                reconnects += 1
                gone = time.monotonic() - began
                writer.write_note("reconnected", at_byte=decoder.stats.bytes, after_seconds=round(gone, 3))
                show.say(f"{port_url}: the port is back after {gone:.1f} s; recording on")
                continue
            if chunk:
                kept.feed(chunk)
                batch = decoder.feed_batch(chunk)
                take_in(batch, decoder.pop_events())
            elif decoder.holding():  # quiet, with whole frames behind a (crafted) header: they must not wait
                take_in(decoder.cut(), decoder.pop_events())
            writer.tick()
            show.update(decoder.stats, unseen, samples, "recording")
    except KeyboardInterrupt:
        pass
    finally:
        if port is not None:
            port.close()
        # A frame the stream ended inside is reported as truncated; frames waiting behind a version 1
        # header still arriving come out here, stored as the bytes that arrived like every other.
        take_in(decoder.close_batch(), decoder.pop_events())
        stats = decoder.stats
        writer.write_note("stopped", stats=stats.__dict__, reconnects=reconnects, samples=samples, unseen=unseen)
        writer.close()
        show.update(stats, unseen, samples, "stopped", force=True)
        if show.tty and status is not None:
            status.write("\n")
    return RecordSummary(stats, reconnects, samples, unseen)
