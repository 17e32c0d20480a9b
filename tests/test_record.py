"""The recorder over real pseudo-terminals, real TCP sockets and real killed processes (docs/recording.md)."""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.tracking.wire.decode import Decoder, FrameBatch, decode_all
from marionette_lang.tracking.wire.mtake import MtakeError, MtakeWriter, read_mtake
from marionette_lang.tracking.wire.protocol import DecodeEvent, EventKind, Frame, crc16, encode_frame, samples
from marionette_lang.tracking.wire.record import RecordError, record

ROOT = Path(__file__).resolve().parents[1]
PATIENCE = 30.0  # seconds before a wait gives up: a guard against hanging, never an assertion about speed


def frame(number: int, leds: int = 30, cams: int = 2) -> Frame:
    rng = np.random.default_rng(number)
    return Frame(number, 1_000 + number * 8_333, tuple(
        samples(np.arange(leds), rng.integers(0, 4096, leds), rng.integers(0, 4096, leds), rng.random(leds) > 0.15)
        for _ in range(cams)))


def wire(numbers: Iterator[int] | range | list[int]) -> list[bytes]:
    return [encode_frame(frame(n)) for n in numbers]


def with_version(data: bytes, version: int) -> bytes:
    body = data[:2] + bytes([version]) + data[3:-2]
    return body + crc16(body).to_bytes(2, "big")


def retime(data: bytes, tx_baud: int, rx_baud: int) -> bytes:
    """What a UART at rx_baud reads from 8N1 bytes sent at tx_baud (mid-bit sampling, 0 on a framing error)."""
    line = [bit for byte in data for bit in (0, *((byte >> i) & 1 for i in range(8)), 1)]
    out, t, ratio = bytearray(), 0, tx_baud / rx_baud
    while t < len(line):
        if line[t] == 1:
            t += 1
            continue
        level = [line[j] if (j := int(t + (m + 0.5) * ratio)) < len(line) else 1 for m in range(10)]
        out.append(sum(bit << i for i, bit in enumerate(level[1:9])) if level[9] else 0)
        t = max(t + 1, int(t + 9.5 * ratio))
    return bytes(out)


def wait_for(condition: Callable[[], bool], what: str) -> None:
    end = time.monotonic() + PATIENCE
    while not condition():
        assert time.monotonic() < end, f"gave up waiting for {what}"
        time.sleep(0.01)


def live_frames(stream: bytes) -> int:
    """How many frames a live decoder has given once every byte has arrived (before close)."""
    return len(Decoder().feed(stream))


def as_tuples(events: list[DecodeEvent]) -> list[tuple[object, ...]]:
    return [(e.kind, e.offset, e.frame_number, e.count, e.message, e.hint) for e in events]


class Recorder:
    """record() in a thread, on a port the test feeds; counts decoded frames through the on_frames hook."""

    def __init__(self, url: str, out: Path, **options: object) -> None:
        self.stop, self.frames, self.out = threading.Event(), 0, out
        self.status = io.StringIO()
        self.batches: list[FrameBatch] = []
        self.error: BaseException | None = None

        def hook(batch: FrameBatch, events: list[DecodeEvent]) -> None:
            self.batches.append(batch)
            self.frames += len(batch)

        def run() -> None:
            try:
                record(url, out, "test-tracker", stop=self.stop, on_frames=hook, status=self.status, **options)
            except BaseException as exc:  # handed to the test thread
                self.error = exc

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    def finish(self) -> str:
        self.stop.set()
        self.thread.join(PATIENCE)
        assert not self.thread.is_alive(), "the recorder did not stop"
        if self.error is not None:
            raise self.error
        return self.status.getvalue()


def record_over_pty(pty_pair: tuple[int, str], stream: bytes, tmp_path: Path) -> tuple[object, str]:
    master, path = pty_pair
    rec = Recorder(path, tmp_path / "take.mtake")
    wait_for(rec.out.exists, "the port to open")  # pyserial empties the input queue as it opens the port
    for i in range(0, len(stream), 1000):
        os.write(master, stream[i:i + 1000])
    expected = live_frames(stream)
    wait_for(lambda: rec.frames >= expected, f"{expected} frames")
    status = rec.finish()
    return read_mtake(rec.out), status


def check_take(take: object, stream: bytes, valid: list[Frame]) -> None:
    """The take holds every valid frame sent, and the very events of one decode of the whole stream."""
    header, batch, events, _, report, _ = take  # type: ignore[misc]
    assert batch.frames() == valid
    reference, expected_events = decode_all(stream)
    assert batch.frames() == reference.frames()
    assert as_tuples(events) == as_tuples(expected_events)
    assert header["tracker"] == "test-tracker" and header["baud"] == 921600
    assert report.problem == "" and report.ignored_bytes == 0


@pytest.mark.parametrize("fault", ["garbage", "truncated", "crc", "numbers", "version"])
def test_each_fault_over_a_pty(fault: str, pty_pair: tuple[int, str], tmp_path: Path) -> None:
    frames = list(range(40))
    data = wire(frames)
    junk = bytes(np.random.default_rng(7).integers(0, 256, 300, dtype=np.uint8))
    if fault == "garbage":
        parts, valid, kinds = [data[0], junk, *data[1:20], b"hello\r\n" * 9, *data[20:]], frames, {"garbage"}
    elif fault == "truncated":
        parts, valid, kinds = [*data[:10], data[10][:100], *data[11:]], frames[:10] + frames[11:], {"truncated", "lost"}
    elif fault == "crc":
        bad = bytearray(data[10])
        bad[40] ^= 0x10
        parts, valid, kinds = [*data[:10], bytes(bad), *data[11:]], frames[:10] + frames[11:], {"crc", "lost"}
    elif fault == "numbers":
        order = [*range(10), 9, 9, *range(15, 40)]
        parts, valid, kinds = wire(order), order, {"duplicate", "lost"}
    else:
        parts = [*data[:10], *(with_version(d, 2) for d in data[10:13]), *data[13:]]
        valid, kinds = frames[:10] + frames[13:], {"version", "lost"}
    stream = b"".join(parts)
    take, status = record_over_pty(pty_pair, stream, tmp_path)
    check_take(take, stream, [frame(n) for n in valid])
    assert {e.kind.value for e in take.events} == kinds  # type: ignore[attr-defined]
    for e in take.events:  # type: ignore[attr-defined]
        assert e.render(pty_pair[1]) in status  # every event was shown, in SPEC section 7's shape
    assert "frames" in status and "stopped" in status


def test_a_baud_mismatch_is_named(pty_pair: tuple[int, str], tmp_path: Path) -> None:
    stream = retime(b"".join(wire(range(60))), 460_800, 921_600)
    take, status = record_over_pty(pty_pair, stream, tmp_path)
    assert len(take.frames) == 0  # type: ignore[attr-defined]
    assert "baud" in {e.kind.value for e in take.events}  # type: ignore[attr-defined]
    assert "check the baud rate (expected 921600)" in status and "set the port to 921600 baud" in status


def test_frames_are_stored_as_the_bytes_that_arrived(pty_pair: tuple[int, str], tmp_path: Path) -> None:
    """An unseen sample with stray u, v bits passes its CRC; re-encoding would zero them, the take must not."""
    odd = bytearray(encode_frame(frame(3))[:-2])
    words = np.frombuffer(bytes(odd[20:]), "<u4").copy()
    k = int(np.flatnonzero(words & 0x80)[0])
    words[k] |= 0x123 << 8
    odd[20:] = words.tobytes()
    odd_frame = bytes(odd) + crc16(bytes(odd)).to_bytes(2, "big")
    stream = b"".join([*wire(range(3)), odd_frame, *wire(range(4, 9))])
    take, _ = record_over_pty(pty_pair, stream, tmp_path)
    assert take.raw == stream  # type: ignore[attr-defined]
    assert encode_frame(take.frames.frame(3)) != odd_frame  # type: ignore[attr-defined]


class Server:
    """A TCP bridge the test can take down and bring back on the same port (as ser2net would restart)."""

    def __init__(self, port: int = 0) -> None:
        self.listener = socket.socket()
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", port))
        self.listener.listen(1)
        self.listener.settimeout(PATIENCE)
        self.port = self.listener.getsockname()[1]

    def send_and_close(self, data: bytes, ready: Callable[[], bool]) -> None:
        """Send once the recorder has opened the port: pyserial discards what was waiting as it opens."""
        conn, _ = self.listener.accept()
        wait_for(ready, "the recorder to open the port")
        conn.sendall(data)
        conn.close()
        self.listener.close()


def test_the_port_vanishes_and_comes_back(tmp_path: Path) -> None:
    data = wire(range(60))
    first, second = b"".join(data[:25]) + data[25][:50], b"".join(data[26:])  # frame 25 is cut by the outage
    server = Server()
    rec = Recorder(f"socket://127.0.0.1:{server.port}", tmp_path / "take.mtake")
    server.send_and_close(first, rec.out.exists)
    wait_for(lambda: "waiting for it to return" in rec.status.getvalue(), "the recorder to see the port go")
    again = Server(server.port)
    again.send_and_close(second, lambda: "the port is back" in rec.status.getvalue())
    wait_for(lambda: rec.frames >= 59, "every frame after the reconnect")
    status = rec.finish()
    take = read_mtake(rec.out)
    assert take.frames.frames() == [frame(n) for n in range(60) if n != 25]
    assert [e.kind.value for e in take.events] == ["truncated", "lost"]
    assert take.events[0].frame_number == 25 and take.events[1].frame_number == 26
    # the bridge closes again after the second half, and the recorder is stopped while it waits
    assert [n["what"] for n in take.notes] == ["disconnected", "reconnected", "disconnected", "stopped"]
    assert "the port is back" in status


def test_a_tty_unplugged_and_plugged_back(tmp_path: Path) -> None:
    """A device path (a symlink, as udev makes for a USB adapter) whose pty goes away and comes back."""
    data = wire(range(50))
    link, ptys = tmp_path / "tracker-tty", []

    def plug() -> int:
        master, slave = os.openpty()
        tty.setraw(slave)
        ptys.append((master, slave))
        (tmp_path / "new-link").symlink_to(os.ttyname(slave))
        os.replace(tmp_path / "new-link", link)
        return master

    master = plug()
    rec = Recorder(str(link), tmp_path / "take.mtake")
    wait_for(rec.out.exists, "the port to open")
    os.write(master, b"".join(data[:20]))
    wait_for(lambda: rec.frames >= live_frames(b"".join(data[:20])), "the first half")
    for fd in ptys.pop():  # unplugged: the recorder's reads fail
        os.close(fd)
    wait_for(lambda: "waiting for it to return" in rec.status.getvalue(), "the recorder to see the port go")
    master = plug()
    wait_for(lambda: "the port is back" in rec.status.getvalue(), "the recorder to reopen the port")
    os.write(master, b"".join(data[20:]))
    wait_for(lambda: rec.frames >= live_frames(b"".join(data)), "the second half")
    rec.finish()
    for fd in ptys.pop():
        os.close(fd)
    take = read_mtake(rec.out)
    assert take.frames.frames() == [frame(n) for n in range(50)] and take.events == []
    assert [n["what"] for n in take.notes] == ["disconnected", "reconnected", "stopped"]


def test_a_port_that_never_opens_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match="cannot open the port"):
        record(str(tmp_path / "no-such-tty"), tmp_path / "take.mtake", status=None)
    assert not (tmp_path / "take.mtake").exists()


CHILD = """
import sys
from marionette_lang.tracking.wire.record import record
record(sys.argv[1], sys.argv[2], "killed", status=None)
"""


def test_sigkill_leaves_every_written_frame_readable(pty_pair: tuple[int, str], tmp_path: Path) -> None:
    master, path = pty_pair
    out = tmp_path / "take.mtake"
    child = subprocess.Popen([sys.executable, "-c", CHILD, path, str(out)], cwd=ROOT)
    sent, running = 0, threading.Event()
    running.set()

    def stream() -> None:
        nonlocal sent
        while running.is_set():
            os.write(master, encode_frame(frame(sent)))
            sent += 1
            time.sleep(0.002)

    writer = threading.Thread(target=stream, daemon=True)
    try:
        wait_for(out.exists, "the port to open")
        writer.start()
        wait_for(lambda: out.exists() and out.stat().st_size > 0 and len(read_mtake(out).frames) >= 100,
                 "100 frames in the take")
        child.send_signal(signal.SIGKILL)
        assert child.wait(PATIENCE) == -signal.SIGKILL
    finally:
        running.clear()
        if writer.is_alive():
            writer.join(PATIENCE)
        if child.poll() is None:
            child.kill()
    take = read_mtake(out)
    n = len(take.frames)
    assert 100 <= n <= sent
    assert take.frames.frames() == [frame(i) for i in range(n)]
    assert take.report.good_bytes + take.report.ignored_bytes == out.stat().st_size
    assert take.header["tracker"] == "killed"


def sample_take(path: Path) -> bytes:
    with MtakeWriter(path, {"port": "test"}) as w:
        for i in range(0, 30, 3):
            w.write_frames(wire(range(i, i + 3)))
            w.write_event(DecodeEvent(EventKind.GARBAGE, i, i, 1, f"event {i}", "a hint"))
            w.write_note("tick", at=i)
    return path.read_bytes()


def test_a_take_cut_at_any_byte_reads_back_a_prefix(tmp_path: Path) -> None:
    whole = sample_take(tmp_path / "whole.mtake")
    full = read_mtake(tmp_path / "whole.mtake")
    assert len(full.frames) == 30 and len(full.events) == 10 and full.report.problem == ""
    cut_file = tmp_path / "cut.mtake"
    last_records = len(whole) - 3 * 900  # the last few frame, event and note records
    records_seen = set()
    for cut in range(last_records, len(whole) + 1):
        cut_file.write_bytes(whole[:cut])
        take = read_mtake(cut_file)
        assert take.frames.frames() == full.frames.frames()[:len(take.frames)]
        assert as_tuples(take.events) == as_tuples(full.events[:len(take.events)])
        assert take.report.good_bytes + take.report.ignored_bytes == cut
        assert (take.report.problem == "") == (take.report.ignored_bytes == 0)
        records_seen.add(take.report.records)
    assert len(records_seen) > 3  # the cuts crossed several record boundaries


def test_damage_stops_the_reader_and_a_writer_appends_after_it(tmp_path: Path) -> None:
    path = tmp_path / "take.mtake"
    whole = bytearray(sample_take(path))
    whole[-20] ^= 0x01  # inside the last record (a note)
    path.write_bytes(bytes(whole) + b"\x07" * 5)
    take = read_mtake(path)
    assert "fails its CRC-32" in take.report.problem and len(take.frames) == 30
    with MtakeWriter(path) as w:  # a restarted recorder: the damaged tail is cut, new records follow
        w.write_frames(wire(range(30, 33)))
    again = read_mtake(path)
    assert again.report.problem == "" and again.frames.frames() == [frame(n) for n in range(33)]
    with pytest.raises(MtakeError, match=r"not a \.mtake file"):
        path.write_bytes(b"RIFF" + bytes(40))
        read_mtake(path)
    path.write_bytes(bytes(whole[:20]))
    with pytest.raises(MtakeError, match="header is cut short"):
        read_mtake(path)


CLI = """
import argparse, sys
from marionette_lang.commands import record
parser = argparse.ArgumentParser()
record.arguments(parser.add_subparsers(dest="command").add_parser(record.NAME))
sys.exit(record.run(parser.parse_args(sys.argv[1:])))
"""


def run_cli(args: list[str], stream: bytes, pty_pair: tuple[int, str], out: Path) -> tuple[int, str]:
    """The command in a real process, fed over a pty, stopped with SIGTERM once its take holds an event or frame."""
    child = subprocess.Popen([sys.executable, "-c", CLI, "record", *args], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(out.exists, "the port to open")
        os.write(pty_pair[0], stream)
        wait_for(lambda: out.exists() and out.stat().st_size > 0 and bool(
            read_mtake(out).events or read_mtake(out).frames), "the take to fill")
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=PATIENCE)
    finally:
        if child.poll() is None:
            child.kill()
    return child.returncode, err


def test_the_command_stops_cleanly_on_sigterm(pty_pair: tuple[int, str], tmp_path: Path) -> None:
    scene, out = tmp_path / "scene.mar", tmp_path / "take.mtake"
    scene.write_text("// a scene\n")
    args = [str(scene), "--port", pty_pair[1], "--tracker", "bench", "--out", str(out)]
    code, err = run_cli(args, b"".join(wire(range(50))), pty_pair, out)
    take = read_mtake(out)
    assert code == 0, err
    assert take.notes[-1]["what"] == "stopped" and take.header["scene_file"] == str(scene)
    assert f"wrote {out}" in err


def test_the_command_names_a_baud_mismatch(pty_pair: tuple[int, str], tmp_path: Path) -> None:
    scene, out = tmp_path / "scene.mar", tmp_path / "take.mtake"
    scene.write_text("// a scene\n")
    args = [str(scene), "--port", pty_pair[1], "--tracker", "bench", "--out", str(out)]
    code, err = run_cli(args, retime(b"".join(wire(range(60))), 230_400, 921_600) * 2, pty_pair, out)
    assert code == 1, err
    assert "error[baud]" in err and "no valid frame arrived" in err


def test_live_options_without_a_scene_are_refused(tmp_path: Path) -> None:
    """--preview and --figure belong to the live solve, which needs --scene (tests/test_live.py runs it)."""
    scene = tmp_path / "scene.mar"
    scene.write_text("// a scene\n")
    for extra in (["--preview"], ["--figure", "ann"]):
        done = subprocess.run([sys.executable, "-c", CLI, "record", str(scene), "--port", "loop://", "--tracker",
                               "t", "--out", str(tmp_path / "t.mtake"), *extra], cwd=ROOT, capture_output=True,
                              text=True)
        assert done.returncode == 2 and "need --scene NAME" in done.stderr
        assert not (tmp_path / "t.mtake").exists()


def test_the_marionette_command_has_record() -> None:
    """`marionette record` is the recorder's own parser, reached from the single entry point."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-m", "marionette_lang", "record", "--help"], capture_output=True,
                         text=True, check=False)
    assert run.returncode == 0 and "--port URL" in run.stdout and "--tracker NAME" in run.stdout
