"""The recorder against a chance header: `fa ce 02 1c 10` in the stream claims a 4,124-byte frame of
another version, and the good frames arriving inside that span must reach the take at once, so a
SIGKILL on a line gone quiet loses none of them (issue 13; docs/recording.md, docs/tracker-protocol.md).

Everything is real: the `marionette record` command in a process of its own, on a pseudo-terminal,
killed with a real signal. Speed (the arrival-to-disk latency) is bench row (13b), not asserted here."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marionette_lang.tracking.wire.decode import Decoder, decode_all
from marionette_lang.tracking.wire.mtake import read_mtake
from marionette_lang.tracking.wire.protocol import EventKind, Frame, crc16, encode_frame, samples

ROOT = Path(__file__).resolve().parents[1]
PATIENCE = 10.0  # seconds: a guard against hanging, never a claim about speed
CHANCE = bytes.fromhex("FACE021C10")  # sync word, version 2, length 4,124: what line noise makes once in ~10^6 bytes


def frame(number: int, leds: int = 30, cams: int = 2) -> Frame:
    rng = np.random.default_rng(number)
    return Frame(number, 1_000 + number * 8_333, tuple(
        samples(np.arange(leds), rng.integers(0, 4096, leds), rng.integers(0, 4096, leds), rng.random(leds) > 0.15)
        for _ in range(cams)))


def wire(numbers: range | list[int]) -> list[bytes]:
    return [encode_frame(frame(n)) for n in numbers]


def other_version(data: bytes, version: int = 2) -> bytes:
    body = data[:2] + bytes([version]) + data[3:-2]
    return body + crc16(body).to_bytes(2, "big")


def wait_for(condition: object, what: str) -> None:
    end = time.monotonic() + PATIENCE
    while not condition():  # type: ignore[operator]
        assert time.monotonic() < end, f"gave up waiting for {what}"
        time.sleep(0.01)


# -- the decoder: a chance header holds nothing back ------------------------------------------------------------


def test_frames_inside_a_chance_headers_span_come_out_as_they_arrive() -> None:
    data = wire(range(110))
    decoder = Decoder()
    assert len(decoder.feed(b"".join(data[:100]))) == 100
    assert decoder.feed(CHANCE) == []  # it may yet be a frame of version 2 ...
    for n in range(100, 110):  # ... until a version 1 frame is whole inside its span
        assert decoder.feed(data[n]) == [frame(n)], n
    events = decoder.pop_events()
    assert [(e.kind, e.offset, e.count) for e in events] == [(EventKind.GARBAGE, 100 * 262, 5)]
    assert "skipped 5 bytes that are not part of any frame, before the frame at byte 26205" in events[0].message
    assert decoder.close() == [] and decoder.pop_events() == []
    stream = b"".join(data[:100]) + CHANCE + b"".join(data[100:])
    batch, offline = decode_all(stream)
    assert batch.frames() == [frame(n) for n in range(110)] and offline == events


def test_a_chance_header_at_the_end_waits_and_is_garbage_at_the_close() -> None:
    decoder = Decoder()
    assert len(decoder.feed(b"".join(wire(range(10))) + CHANCE)) == 10
    assert decoder.pop_events() == []
    assert decoder.close() == []
    (event,) = decoder.pop_events()
    assert event.kind == EventKind.GARBAGE and event.count == 5 and "at the end of the stream" in event.message


def test_a_whole_frame_of_another_version_is_still_a_version_event() -> None:
    data = wire(range(6))
    stream = b"".join([data[0], CHANCE, data[1], other_version(data[2]), data[3], other_version(data[4], 7), data[5]])
    batch, events = decode_all(stream)
    assert [f.number for f in batch.frames()] == [0, 1, 3, 5]
    assert [e.kind.value for e in events] == ["garbage", "version", "lost", "version", "lost"]


# a version 1 header whose length agrees with its layout (8 cameras of 128 samples: 4,124 bytes): line
# noise cannot make one, a hostile sender can
CRAFTED = b"\xfa\xce\x01\x1c\x10\x08" + (7).to_bytes(4, "little") + bytes(8) + b"\x80" * 8


def test_a_crafted_header_is_cut_when_the_line_goes_quiet() -> None:
    """Behind a plausible version 1 header the frames wait (it may be a frame holding them as its
    samples), until the recorder, on a quiet read, `cut`s it: truncated, and the frames come out."""
    data = wire(range(20))
    decoder = Decoder()
    assert len(decoder.feed(b"".join(data[:10]) + CRAFTED + b"".join(data[10:15]))) == 10
    assert decoder.holding()
    assert decoder.cut().frames() == [frame(n) for n in range(10, 15)] and not decoder.holding()
    (event,) = decoder.pop_events()
    assert event.kind == EventKind.TRUNCATED and event.offset == 2620 and event.frame_number == 7
    assert event.message == "frame 7 at byte 2620 was cut short after 26 of 4124 bytes by the next frame; dropped"
    assert decoder.feed(b"".join(data[15:])) == [frame(n) for n in range(15, 20)] and decoder.pop_events() == []
    waiting = Decoder()  # a real frame still arriving, nothing behind it: never cut
    assert len(waiting.feed(b"".join(data[:3]) + data[3][:100])) == 3 and not waiting.holding()


def hostile_stream() -> bytes:
    """Chance headers (claiming short and long spans) before, between and inside frames, a real
    version 2 frame, one whose claimed span ends inside a frame, and garbage."""
    data = wire(range(40))
    rng = np.random.default_rng(13)
    near = b"\xfa\xce\x03" + (300).to_bytes(2, "little")  # ends inside the next frame
    parts = [CHANCE, data[0], data[1], CHANCE, rng.bytes(50), data[2], near, data[3], data[4], CHANCE, CHANCE,
             *data[5:12], other_version(data[12]), data[13], data[14][:100], CHANCE, *data[15:30], rng.bytes(9),
             CHANCE, data[30], b"\xfa\xce\x01", CHANCE, *data[31:40], CHANCE]
    return b"".join(parts)


def test_one_byte_at_a_time_gives_what_one_decode_gives() -> None:
    stream = hostile_stream()
    batch, events = decode_all(stream)
    assert len(batch) == 38 and {"garbage", "version", "truncated", "lost"} <= {e.kind.value for e in events}
    decoder, got = Decoder(), []
    for i in range(len(stream)):
        got += decoder.feed(stream[i:i + 1])
    assert got == batch.frames()  # every frame before the close: none waited behind a chance header
    assert decoder.close() == [] and decoder.pop_events() == events


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 3000), max_size=30))
def test_any_split_gives_what_one_decode_gives(sizes: list[int]) -> None:
    stream = hostile_stream()
    batch, events = decode_all(stream)
    decoder, got, at = Decoder(), [], 0
    for size in [*sizes, len(stream)]:
        got += decoder.feed(memoryview(stream)[at:at + size])
        at += size
    assert got == batch.frames() and decoder.close() == [] and decoder.pop_events() == events


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_random_chance_headers_never_cost_a_frame(data: st.DataObject) -> None:
    frames = wire(range(data.draw(st.integers(1, 12))))
    parts: list[bytes] = []
    for f in frames:
        if data.draw(st.booleans()):
            version = data.draw(st.integers(2, 255))
            parts.append(b"\xfa\xce" + bytes([version]) + data.draw(st.integers(7, 4124)).to_bytes(2, "little"))
        parts.append(f)
    stream = b"".join(parts)
    batch, events = decode_all(stream)
    assert len(batch) == len(frames)  # a frame of another version would need its CRC to pass by chance
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    decoder = Decoder()
    got = [f for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True) for f in decoder.feed(stream[a:b])]
    assert got == batch.frames() and decoder.close() == [] and decoder.pop_events() == events


# -- the command, killed on a quiet line ------------------------------------------------------------------------


def start_recorder(tmp_path: Path, port: str) -> tuple[subprocess.Popen[str], Path]:
    scene, out = tmp_path / "scene.mar", tmp_path / "take.mtake"
    scene.write_text("// a scene\n")
    child = subprocess.Popen([sys.executable, "-m", "marionette_lang", "record", str(scene), "--port", port,
                              "--tracker", "hostile", "--out", str(out)], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        wait_for(lambda: holds(child.pid, out), "the port to open")  # pyserial empties the input queue as it opens
    except BaseException:
        child.kill()
        child.wait()
        raise
    return child, out


def holds(pid: int, path: Path) -> bool:
    """Whether process pid has `path` open: the recorder opens its take once the port is open and emptied."""
    try:
        fds = os.listdir(f"/proc/{pid}/fd")
    except OSError:
        return False
    for fd in fds:
        try:
            if os.readlink(f"/proc/{pid}/fd/{fd}") == str(path):
                return True
        except OSError:
            continue
    return False


def frames_in(out: Path) -> int:
    return len(read_mtake(out).frames) if out.exists() else 0


@pytest.mark.parametrize("where", ["before the last 10 frames", "after all 110 frames", "crafted"])
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_a_quiet_line_behind_a_chance_header_loses_nothing(where: str, how: signal.Signals,
                                                           pty_pair: tuple[int, str], tmp_path: Path) -> None:
    """The issue's reproducer: 110 frames with the chance header among them, then silence. SIGKILL once
    the take holds what was sent (it did not, before: 100 of 110) keeps as much as SIGINT."""
    master, port = pty_pair
    data = wire(range(110))
    split = 110 if where.startswith("after") else 100
    child, out = start_recorder(tmp_path, port)
    try:
        os.write(master, b"".join(data[:split]) + (CRAFTED if where == "crafted" else CHANCE) + b"".join(data[split:]))
        wait_for(lambda: frames_in(out) == 110, "all 110 frames in the take while the line is quiet")
        time.sleep(0.1)  # still quiet
        child.send_signal(how)
        _, err = child.communicate(timeout=PATIENCE)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    take = read_mtake(out)
    assert take.frames.frames() == [frame(n) for n in range(110)]
    assert take.raw == b"".join(data)  # stored as the bytes that arrived
    assert take.report.problem == "" and take.report.ignored_bytes == 0
    if how == signal.SIGKILL:
        assert child.returncode == -signal.SIGKILL
        assert take.notes == [] and (take.events == [] if split == 110 else len(take.events) == 1)
    else:
        assert child.returncode == 0, err
        # the chance header's 5 bytes, as garbage; the crafted one, cut short on the quiet line
        assert [e.kind.value for e in take.events] == (["truncated"] if where == "crafted" else ["garbage"])
        assert take.notes[-1]["what"] == "stopped"


def test_frames_between_kills_are_all_kept(pty_pair: tuple[int, str], tmp_path: Path) -> None:
    """Kill and restart the command five times, each time mid-stream behind a fresh chance header:
    the one take holds every frame sent, in order (each restart appends after the last good record)."""
    master, port = pty_pair
    data, sent = wire(range(150)), 0
    for _ in range(5):
        child, out = start_recorder(tmp_path, port)
        try:
            for n in range(sent, sent + 30):
                os.write(master, (CHANCE if n % 7 == 3 else b"") + data[n])
                time.sleep(0.004)
            sent += 30
            wait_for(lambda out=out, sent=sent: frames_in(out) == sent, f"{sent} frames in the take")
            child.send_signal(signal.SIGKILL)
            child.wait(PATIENCE)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    take = read_mtake(tmp_path / "take.mtake")
    assert take.frames.frames() == [frame(n) for n in range(150)] and take.report.problem == ""
