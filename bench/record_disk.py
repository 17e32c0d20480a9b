"""Row (13b): how soon each frame is in the take, arrival to disk, with chance headers on the line.

`marionette record` runs as the command does, in a process of its own, on a real pseudo-terminal.
A writer thread here plays the tracker at 120 Hz and notes `perf_counter_ns` (CLOCK_MONOTONIC, one
clock for both processes) just before each frame's write, the moment its last byte arrives; a
poller thread reads the take as it grows (every 0.5 ms) and notes when each frame's record is in
the file: the OS holds it then, so a SIGKILL can no longer lose it. The subject's stream has the
chance header `fa ce 02 1c 10` (claiming a 4,124-byte frame of version 2) before every 20th frame,
and after every 100th header the line goes quiet for 0.25 s with frames inside the header's span:
before issue 13 those frames waited for 4,124 more bytes (131 ms of a 120 Hz stream), and on a
quiet line for ever. The baseline is the same frames without the headers or the pauses."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.timing import Row, Timing, work_dir
from marionette_lang.tracking.wire.decode import decode_all
from marionette_lang.tracking.wire.protocol import Frame, encode_frame, samples

RATE = 120.0
FRAMES = 600  # a session: 5 s at 120 Hz
ROUNDS = 2
TARGET = 50e-3  # seconds, the acceptance line: every frame on disk within 50 ms of its arrival
CHANCE = bytes.fromhex("FACE021C10")
EVERY = 20  # a chance header before every 20th frame ...
QUIET = 0.25  # ... and the line quiet this long after 3 frames behind every 5th of them
ROOT = Path(__file__).resolve().parent.parent


def frames() -> list[bytes]:
    rng = np.random.default_rng(13)
    out = []
    for n in range(FRAMES):
        seen = rng.random((2, 30)) > 0.1
        out.append(encode_frame(Frame(n, 1_000 + n * 8_333, tuple(
            samples(np.arange(30), rng.integers(0, 4096, 30), rng.integers(0, 4096, 30), seen[c]) for c in range(2)))))
    return out


@dataclass(frozen=True)
class Session:
    arrived: np.ndarray  # (F,) ns, just before each frame's write
    on_disk: np.ndarray  # (F,) ns, when the poller first saw its record; -1 never

    @property
    def latency(self) -> np.ndarray:
        return (self.on_disk[self.on_disk >= 0] - self.arrived[self.on_disk >= 0]) / 1e9

    @property
    def lost(self) -> int:
        return int((self.on_disk < 0).sum())


class Poller:
    """Reads the take as it grows and notes when each frame number is first in it."""

    def __init__(self, path: Path, seen: np.ndarray) -> None:
        self.path, self.seen, self.running = path, seen, True
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        while not self.path.exists() and self.running:
            time.sleep(0.0005)
        with self.path.open("rb") as f:
            data, at = b"", -1
            while self.running:
                more = f.read()
                if not more:
                    time.sleep(0.0005)
                    continue
                now = time.perf_counter_ns()
                data += more
                if at < 0:  # the header: magic, version, length, JSON, CRC
                    if len(data) < 14 or len(data) < 14 + struct.unpack_from("<I", data, 10)[0] + 4:
                        continue
                    at = 14 + struct.unpack_from("<I", data, 10)[0] + 4
                while len(data) - at >= 5:  # whole records: length, type, payload, CRC
                    length, kind = struct.unpack_from("<IB", data, at)
                    if len(data) - at < 4 + length + 4:
                        break
                    if kind == 1:
                        numbers = decode_all(data[at + 5:at + 4 + length])[0].number
                        numbers = numbers[numbers < len(self.seen)]
                        fresh = numbers[self.seen[numbers] < 0]
                        self.seen[fresh] = now
                    at += 4 + length + 4

    def stop(self) -> None:
        self.running = False
        self.thread.join(10)


def session(wire: list[bytes], hostile: bool) -> Session:
    n, period = len(wire), 1 / RATE
    arrived, on_disk = np.full(n, -1, np.int64), np.full(n, -1, np.int64)
    master, slave = os.openpty()
    tty.setraw(slave)
    folder = work_dir("record_disk")
    scene, out = folder / "scene.mar", folder / "take.mtake"
    scene.write_text("// the scene the take is for\n")
    out.unlink(missing_ok=True)
    child = subprocess.Popen([sys.executable, "-m", "marionette_lang", "record", str(scene), "--port",
                              os.ttyname(slave), "--tracker", "bench", "--out", str(out)], cwd=ROOT,
                             stderr=subprocess.DEVNULL)
    poller = Poller(out, on_disk)
    try:
        end = time.monotonic() + 30
        while not (out.exists() and out.stat().st_size > 0):  # the port is open and emptied: the take is made after
            if time.monotonic() > end or child.poll() is not None:
                raise SystemExit("bench: row (13b): the recorder did not start")
            time.sleep(0.01)
        time.sleep(0.2)
        start, headers = time.perf_counter(), 0
        for k, chunk in enumerate(wire):
            if hostile and k % EVERY == 0:
                os.write(master, CHANCE)
                headers += 1
            if (wait := start + k * period - time.perf_counter()) > 0:
                time.sleep(wait)
            arrived[k] = time.perf_counter_ns()
            view = memoryview(chunk)
            while view:
                view = view[os.write(master, view):]
            if hostile and k % EVERY == 3 and headers % 5 == 0:  # frames inside the header's span, then quiet
                time.sleep(QUIET)
                start += QUIET
        end = time.monotonic() + 5
        while (on_disk < 0).any() and time.monotonic() < end:
            time.sleep(0.01)
    finally:
        poller.stop()
        child.send_signal(signal.SIGTERM)
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        os.close(master)
        os.close(slave)
        out.unlink(missing_ok=True)
    return Session(arrived, on_disk)


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms"


def describe(name: str, kind: list[Session]) -> tuple[str, np.ndarray, int]:
    lat = np.concatenate([s.latency for s in kind])
    lost = sum(s.lost for s in kind)
    return (f"{name}: p50 {ms(float(np.median(lat)))}, p99 {ms(float(np.percentile(lat, 99)))}, max "
            f"{ms(float(lat.max()))} over {len(lat):,} frames; {lost} never in the take"), lat, lost


def run() -> Row:
    wire = frames()
    clean: list[Session] = []
    hostile: list[Session] = []
    for _ in range(ROUNDS):
        clean.append(session(wire, hostile=False))
        hostile.append(session(wire, hostile=True))
    a_text, a, a_lost = describe("With chance headers and quiet pauses (the subject)", hostile)
    b_text, b, _ = describe("Clean stream (the baseline)", clean)
    held = np.concatenate([(np.arange(FRAMES) % EVERY < 4)[s.on_disk >= 0] for s in hostile])
    behind = a[held]
    passed = float(a.max()) <= TARGET and a_lost == 0
    details = [
        f"{FRAMES} frames of {len(wire[0])} bytes a session at {RATE:g} Hz, {ROUNDS} sessions of each kind, "
        "alternating; `marionette record` in a process of its own on a raw pty; a poller thread reads the take "
        "every 0.5 ms, so a frame's figure includes up to 0.5 ms of polling.",
        a_text + ".",
        f"Of those, the {len(behind):,} frames right behind a chance header (inside its claimed span): p50 "
        f"{ms(float(np.median(behind)))}, max {ms(float(behind.max()))}, the quiet pauses included.",
        b_text + ".",
        f"Judged on the subject: every frame on disk within {TARGET * 1e3:.0f} ms of its arrival (the max), none "
        "missing. The take is the file the OS holds: a SIGKILL after that moment loses nothing of it.",
    ]
    return Row("13b", "recorder: arrival to disk, chance headers on the line",
               f"chance headers (p99 {ms(float(np.percentile(a, 99)))}, max {ms(float(a.max()))})",
               f"clean (p99 {ms(float(np.percentile(b, 99)))}, max {ms(float(b.max()))})",
               Timing(tuple(a.tolist())), Timing(tuple(b.tolist())), "hostile / clean p50",
               float(np.median(a) / np.median(b)), f"reported; max <= {TARGET * 1e3:.0f} ms, 0 lost", passed, details)
