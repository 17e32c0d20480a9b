"""Row (5b): live latency over a real pseudo-terminal at 921,600 baud and 120 Hz, byte written to
angles available: `marionette record --scene`'s recorder and live take against decoding alone.

The stream of row (5a) (bench/tracked.py) goes down a pty: a writer process, the tracker, writes
each frame at its 120 Hz tick and notes `perf_counter_ns` (CLOCK_MONOTONIC, one clock for both
processes) just before the write. The subject is what `marionette record --scene` runs: `record`
on the pty's other end (pyserial at 921,600 baud) writing the take file, its `on_frames` hook
feeding a `LiveTake`, whose thread solves and reports each frame's angles (`on_solved`): a frame's
latency ends there. The baseline is a bare select-and-read loop feeding the decoder. A third kind
solves on the reading thread itself, and one more session frame by frame; `step` is timed alone.
Backlog: frames written but not yet through when a frame is done. Kinds alternate, 1,200 frames a
session. The hypervisor's steal time over the sessions is reported: on a shared host it moves the
tail more than the code does."""

from __future__ import annotations

import gc
import os
import pickle
import select
import subprocess
import sys
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import serial

from bench.timing import Row, Timing, work_dir
from bench.tracked import RATE, Take, take
from marionette_lang.tracking.simulator.simulate import frame_sizes
from marionette_lang.tracking.solving.live import LiveSolver
from marionette_lang.tracking.solving.live_take import LiveTake
from marionette_lang.tracking.wire.decode import Decoder
from marionette_lang.tracking.wire.protocol import BAUD
from marionette_lang.tracking.wire.record import record

TARGET_P99 = 10e-3  # seconds
ROUNDS = 2
# A session's subject: what runs on each read's (F, C, 128, 2) codes of consecutive frames (the
# latency path), and what runs once their angles are out (the solver's `settle`).
Subject = tuple[Callable[[np.ndarray], object], Callable[[], object]]


@dataclass(frozen=True)
class Session:
    written: np.ndarray  # (F,) ns, just before each frame's write
    late: np.ndarray  # (F,) ns, how far after its tick each write started
    done: np.ndarray  # (F,) ns, when the frame's angles (or, decoding only, its codes) were ready; -1 never
    lost: int  # frames written and never decoded

    @property
    def latency(self) -> np.ndarray:
        got = self.done >= 0
        return (self.done[got] - self.written[got]) / 1e9

    @property
    def backlog(self) -> np.ndarray:
        """Frames written but not yet through when each received frame was done (itself not counted)."""
        got = np.flatnonzero(self.done >= 0)
        return np.searchsorted(self.written, self.done[got], side="right") - got - 1


def solving(t: Take, per_frame: bool = False) -> Subject:
    """A fresh solver's `steps`, which solves the frames of one read together as the live take
    catches up, or (`per_frame`) its `step` frame after frame; and its `settle`."""
    s = LiveSolver(t.tracker, t.body, t.rig)
    return (lambda codes: [s.step(c) for c in codes]) if per_frame else s.steps, s.settle


def split(data: bytes) -> list[bytes]:
    out, at = [], 0
    for size in frame_sizes(data):
        out.append(data[at:at + size])
        at += size
    return out


# The tracker, in a process of its own: each frame at its tick (ns), then the times of the writes.
WRITER = """
import os, pickle, sys, time
master = int(sys.argv[1])
with open(sys.argv[2], "rb") as f:
    frames, wire, start, period = pickle.load(f)
free, written = start, []  # the line is busy until `free`: a late writer sends at line rate, not at once
for k, chunk in enumerate(frames):
    if (wait := max(start + k * period, free) - time.perf_counter_ns()) > 0:
        time.sleep(wait / 1e9)
    written.append(time.perf_counter_ns())
    free = written[-1] + wire[k]
    view = memoryview(chunk)
    while view:
        view = view[os.write(master, view):]
print(*written)
"""


# A session's reader: given the pty's device, the frame count, `done` to fill with the time each
# frame's angles (or codes) were out, and whether the writer has ended, it reads until all are done.
Reader = Callable[[str, int, np.ndarray, Callable[[], bool]], None]


def inline(subject: Subject | None) -> Reader:
    """A bare loop: pyserial waits in select and reads what is waiting, the decoder's batch goes to
    `subject` on this thread (None: decoding only)."""

    def read(device: str, n: int, done: np.ndarray, writer_gone: Callable[[], bool]) -> None:
        port = serial.Serial(device, BAUD, timeout=0.2)
        decoder, got = Decoder(), 0
        try:
            while got < n:
                ready = select.select([port.fileno()], [], [], 0.2)[0]  # as the recorder reads: what is waiting
                data = port.read(port.in_waiting or 1) if ready else b""
                if not data:
                    if writer_gone():
                        break
                    continue
                batch = decoder.feed_batch(data)
                if not len(batch):
                    continue
                if subject is not None:
                    subject[0](batch.codes())
                number = batch.number[batch.number < n]
                done[number] = time.perf_counter_ns()
                got += len(batch)
                if subject is not None:
                    subject[1]()
        finally:
            port.close()

    return read


def recorder(t: Take) -> Reader:
    """`marionette record --scene`'s own parts: `record` reading the port and writing the take, its
    `on_frames` hook queueing for a `LiveTake`, whose thread solves and reports each frame's angles
    through `on_solved`."""

    solver = LiveSolver(t.tracker, t.body, t.rig)  # before the session freezes the heap, as record_cli builds it

    def read(device: str, n: int, done: np.ndarray, writer_gone: Callable[[], bool]) -> None:
        def solved(numbers: np.ndarray, _angles: np.ndarray, _root_at: np.ndarray) -> None:
            now = time.perf_counter_ns()
            done[numbers[numbers < n]] = now

        gone: list[float] = []

        def stop() -> bool:  # every frame through, or the writer gone a second (the rest never came)
            if writer_gone() and not gone:
                gone.append(time.monotonic())
            return bool((done >= 0).all()) or bool(gone and time.monotonic() - gone[0] > 1.0)

        live = LiveTake(solver, on_solved=solved).start()
        out = work_dir("live") / "recorded.mtake"
        try:
            record(device, out, t.tracker.name, reconnect=False, on_frames=live.feed, status=None, live=live,
                   stop=stop)
        finally:
            live.stop()
            out.unlink(missing_ok=True)

    return read


def session(frames: list[bytes], reader: Reader) -> Session:
    """One pass of every frame through a fresh pty at RATE Hz. The writer is a process started afresh:
    the tracker is no part of the reader's interpreter (a thread would take the GIL from it at every
    frame), nor of its memory (a fork would make the reader copy its pages as it writes them). The
    objects made before are frozen out of the garbage collector's passes, as `marionette record` does."""
    n, period = len(frames), round(1e9 / RATE)
    done = np.full(n, -1, np.int64)
    master, slave = os.openpty()
    writer: subprocess.Popen[str] | None = None
    try:
        tty.setraw(slave)
        start = time.perf_counter_ns() + 300_000_000  # CLOCK_MONOTONIC: the writer's clock too
        job = work_dir("live") / "frames.pickle"
        job.write_bytes(pickle.dumps((frames, [wire_ns(f) for f in frames], start, period)))
        gc.collect()
        gc.freeze()
        writer = subprocess.Popen([sys.executable, "-I", "-c", WRITER, str(master), str(job)], pass_fds=(master,),
                                  stdout=subprocess.PIPE, text=True)
        reader(os.ttyname(slave), n, done, lambda: writer is not None and writer.poll() is not None)
        stamps = writer.communicate(timeout=60)[0].split()
    finally:
        gc.unfreeze()
        if writer is not None and writer.poll() is None:
            writer.kill()
            writer.wait()
        os.close(master)
        os.close(slave)
    written = np.full(n, -1, np.int64)
    written[:len(stamps)] = np.array(stamps, dtype=np.int64)
    late = np.where(written >= 0, written - (start + period * np.arange(n)), 0)
    return Session(written, late, done, int((done < 0).sum()))


def wire_ns(chunk: bytes) -> int:
    """How long a frame takes on the line: 8N1 is ten bits a byte."""
    return round(len(chunk) * 10 / BAUD * 1e9)


def cpu_ticks() -> np.ndarray:
    """(stolen, all) CPU ticks since boot from /proc/stat: what the hypervisor gave other machines."""
    try:
        ticks = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return np.zeros(2)
    return np.array([ticks[7] if len(ticks) > 7 else 0, sum(ticks[:8])], dtype=np.float64)


@dataclass(frozen=True)
class Summary:
    """Sessions of one kind pooled: latencies in seconds, backlog in frames."""

    latency: Timing
    p99: float
    backlog: int
    lost: int
    late_p99: float  # the writer's lateness against its ticks
    tick_p99: float  # latency counted from the tick instead of the write

    @staticmethod
    def of(sessions: list[Session]) -> Summary:
        latency = np.concatenate([x.latency for x in sessions])
        late = np.concatenate([x.late for x in sessions]) / 1e9
        tick = np.concatenate([x.latency + x.late[x.done >= 0] / 1e9 for x in sessions])
        return Summary(Timing(tuple(latency.tolist())), float(np.percentile(latency, 99)),
                       int(max(x.backlog.max(initial=0) for x in sessions)), sum(x.lost for x in sessions),
                       float(np.percentile(late, 99)), float(np.percentile(tick, 99)))

    @property
    def short(self) -> str:
        return f"p99 {ms(self.p99)}, backlog {self.backlog}, lost {self.lost}"

    def text(self, name: str) -> str:
        return (f"{name}: p50 {ms(self.latency.median)}, p99 {ms(self.p99)}, max {ms(max(self.latency.samples))}; "
                f"largest backlog {self.backlog} frames; {self.lost} frames lost; the writer's lateness p99 "
                f"{ms(self.late_p99)}, and from the ticks latency p99 {ms(self.tick_p99)}.")


def ms(seconds: float) -> str:
    return f"{seconds * 1e3:.2f} ms"


def run() -> Row:
    t = take()
    frames = split(t.data)
    codes = Decoder().feed_batch(t.data).codes()
    alone, after = np.zeros(len(codes)), np.zeros(len(codes))
    solving(t, per_frame=True)[0](codes[:120])  # the warm-up, then each frame's step timed alone
    solve, settle = solving(t, per_frame=True)
    for i in range(len(codes)):
        began = time.perf_counter()
        solve(codes[i:i + 1])
        alone[i] = time.perf_counter() - began
        settle()
        after[i] = time.perf_counter() - began - alone[i]
    base: list[Session] = []
    sub: list[Session] = []
    bare: list[Session] = []
    ticks = cpu_ticks()
    for _ in range(ROUNDS):
        base.append(session(frames, inline(None)))
        sub.append(session(frames, recorder(t)))
        bare.append(session(frames, inline(solving(t))))
    per_frame = session(frames, inline(solving(t, per_frame=True)))
    stolen, every = cpu_ticks() - ticks
    b, a, c = Summary.of(base), Summary.of(sub), Summary.of(bare)
    passed = a.p99 <= TARGET_P99 and a.lost == 0 and a.backlog <= 1
    wire = wire_ns(frames[0]) / 1e9
    details = [
        f"{len(frames):,} frames of {len(frames[0])} bytes a session (10 s at {RATE:g} Hz, the take of row (5a)), "
        f"{ROUNDS} sessions of each kind, alternating; the pty is set raw and read through pyserial at {BAUD:,} baud.",
        b.text("Decode only (a bare select-and-read loop, the decoder)"),
        a.text("The subject, `marionette record --scene`'s own parts: `record` reads the port and appends each "
               "frame to a take file, its `on_frames` hook queues the batch for a `LiveTake`, whose thread solves "
               "what is queued with `LiveSolver.steps` and reports the angles (`on_solved`), then `settle`s"),
        c.text("Decode + LiveSolver.steps on the reading thread (no take file, no thread handoff)"),
        f"LiveSolver.step alone, on the {len(alone):,} frames decoded beforehand: p50 {ms(float(np.median(alone)))}, "
        f"p99 {ms(float(np.percentile(alone, 99)))}, and its `settle` after it (off the latency path) p50 "
        f"{ms(float(np.median(after)))}, against {ms(1 / RATE)} between frames. Run back to back it stays in the "
        "caches; a frame every 8.3 ms with other work between finds them cold, and the same step then takes about "
        "twice as long (measured with a sleep or a busy loop between steps), which is what the sessions see.",
        Summary.of([per_frame]).text("Decode + LiveSolver.step frame by frame (no catching up), one more session"),
        f"The hypervisor took {stolen / max(every, 1):.0%} of the CPUs' time over the sessions (steal, /proc/stat): "
        "time the reader waited for a CPU, which no code wins back. `step alone` shows how slow the CPUs were.",
        "Each session freezes the objects made before it out of the garbage collector's passes "
        "(`gc.freeze`), as `marionette record` does once it is set up: unfrozen, one full pass over this "
        "process's heap stalled a session by some 50 ms.",
        "The writer is a process of its own, as the tracker is: a writer thread would share the reader's GIL, "
        "and on this machine its wake-ups (one forced GIL switch a frame) added 1 to 5 ms to the subject's p99. "
        f"A late writer sends its frames no faster than the line carries them ({ms(wire)} a frame at {BAUD:,} "
        "baud, 8N1). A pty takes a write at once, so a frame's own time on a real wire is not in these figures; "
        f"at {RATE:g} Hz the stream fills {wire * RATE:.0%} of the line.",
        "Backlog: frames written but not yet through when a frame is done; kept up means never more than 1. A reader "
        "that falls behind fills the pty's buffer, and then the writer's writes block (a real line would overrun and "
        "lose bytes instead): the latency from the ticks shows it.",
        "Judged on the subject: p99 <= 10 ms, no frame lost, kept up; the ratio of the p50s is reported. On the "
        "shared 2-core machine the tail moves from run to run.",
    ]
    return Row("5b", f"live latency, pty at {BAUD:,} baud, {RATE:g} Hz, byte written to angles",
               f"record + LiveTake ({a.short})", f"decode only ({b.short})", a.latency, b.latency,
               "live / decode p50", a.latency.median / b.latency.median, "reported; p99 <= 10 ms, 0 lost, backlog <= 1",
               passed, details)
