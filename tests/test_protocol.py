"""The tracker wire protocol (issue 5): frames, resync, fault events, the text form, speed."""

from __future__ import annotations

import bisect
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marionette_lang.tracking.wire.decode import Decoder, decode_all
from marionette_lang.tracking.wire.protocol import (
    BAUD,
    HEADER,
    HINT_AFTER,
    MISSING,
    SAMPLE,
    DecodeEvent,
    EventKind,
    Frame,
    ProtocolError,
    crc16,
    encode_frame,
    samples,
)
from marionette_lang.tracking.wire.text import TEXT_HEADER, format_text, parse_text, read_text

DOC = Path(__file__).resolve().parents[1] / "docs" / "tracker-protocol.md"


def frame(number: int, time_us: int | None = None, cams: int = 2, leds: int = 30, seed: int | None = None) -> Frame:
    rng = np.random.default_rng(number if seed is None else seed)
    t = 1_000 + number * 8_333 if time_us is None else time_us
    return Frame(number, t, tuple(samples(np.arange(leds), rng.integers(0, 4096, leds), rng.integers(0, 4096, leds),
                                          rng.random(leds) > 0.15) for _ in range(cams)))


def kinds(events: list[DecodeEvent]) -> list[str]:
    return [e.kind.value for e in events]


def with_version(data: bytes, version: int) -> bytes:
    """A CRC-correct frame claiming another protocol version."""
    body = data[:2] + bytes([version]) + data[3:-2]
    return body + crc16(body).to_bytes(2, "big")


def crc_reference(data: bytes) -> int:
    """CRC-16/CCITT-FALSE bit by bit, straight from its definition: poly 0x1021, init 0xFFFF, MSB first."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def uart(data: bytes, tx_baud: int, rx_baud: int) -> bytes:
    """What a UART at rx_baud reads from 8N1 bytes sent back to back at tx_baud: it waits for a falling
    edge, samples each bit in the middle of its own bit time, and delivers 0x00 on a framing error."""
    line = [bit for byte in data for bit in (0, *((byte >> i) & 1 for i in range(8)), 1)]
    edges = [i for i in range(len(line)) if line[i] == 0 and (i == 0 or line[i - 1] == 1)]
    out, t, ratio = bytearray(), 0.0, tx_baud / rx_baud
    while (k := bisect.bisect_left(edges, math.ceil(t - 1e-9))) < len(edges):  # t counts tx bit times
        start = edges[k]
        level = [line[j] if (j := int(start + (m + 0.5) * ratio)) < len(line) else 1 for m in range(10)]
        if level[0] == 0:
            out.append(sum(bit << i for i, bit in enumerate(level[1:9])) if level[9] else 0)
        t = start + (9.5 if level[0] == 0 else 0.5) * ratio
    return bytes(out)


@st.composite
def frames(draw: st.DrawFn) -> Frame:
    cams = []
    for _ in range(draw(st.integers(1, 4))):
        rows = draw(st.lists(st.tuples(st.integers(0, 127), st.integers(0, 4095), st.integers(0, 4095), st.booleans()),
                             max_size=40))
        ids, u, v, seen = (np.array(c, np.int64) for c in zip(*rows, strict=True)) if rows else ([],) * 4
        cams.append(samples(ids, u, v, np.asarray(seen, bool)))
    return Frame(draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 2**64 - 1)), tuple(cams))


# -- the layout ---------------------------------------------------------------------------------------------


def test_crc_is_ccitt_false() -> None:
    assert crc16(b"123456789") == 0x29B1 == crc_reference(b"123456789")  # the catalogue's check value
    rng = np.random.default_rng(5)
    for n in (0, 1, 7, 260, 1000):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert crc16(data) == crc_reference(data)
    data = encode_frame(frame(3))
    assert crc16(data) == 0  # sent most significant byte first, so the whole frame checks to zero


def test_every_byte_of_a_frame() -> None:
    f = Frame(123, 1_025_000, (samples([0, 1, 2], [2048, 9, 17], [1031, 9, 4095], [True, False, True]),
                               samples([0, 2], [2000, 5], [1000, 6])))
    data = encode_frame(f)
    assert data[:2] == b"\xfa\xce" and data[2] == 1 and int.from_bytes(data[3:5], "little") == len(data) == 42
    assert data[5] == 2 and int.from_bytes(data[6:10], "little") == 123
    assert int.from_bytes(data[10:18], "little") == 1_025_000 and data[18:20] == bytes([3, 2])
    words = np.frombuffer(data[20:40], "<u4")
    assert words[0] == 0 | 2048 << 8 | 1031 << 20 and words[1] == 1 | 0x80  # unseen: flag set, u = v = 0
    assert int.from_bytes(data[40:], "big") == crc16(data[:40])


def test_thirty_leds_on_two_cameras_fit_the_line_at_120_hz() -> None:
    size = len(encode_frame(frame(0, cams=2, leds=30)))
    assert size == HEADER + 2 + 4 * 60 + 2 == 262
    rate = BAUD / 10 / size  # 8N1: ten bits a byte
    assert rate > 2.5 * 120, rate  # 351.8 frames/s


@settings(max_examples=150, deadline=None)
@given(frames())
def test_binary_round_trip(f: Frame) -> None:
    data = encode_frame(f)
    batch, events = decode_all(data)
    assert batch.frames() == [f] and events == []
    decoder = Decoder()
    assert decoder.feed(data) == [f] and decoder.close() == [] and decoder.pop_events() == []


@settings(max_examples=150, deadline=None)
@given(frames())
def test_text_round_trip(f: Frame) -> None:
    line = format_text(f)
    back = parse_text(line)
    assert back == f and encode_frame(back) == encode_frame(f) and format_text(back) == line


def test_the_documented_example() -> None:
    doc = DOC.read_text()
    hex_block, text_block = re.findall(r"```(?:hex|text)\n(.*?)```", doc.split("## Worked example")[1], re.S)[:2]
    data = bytes.fromhex(" ".join(line.split(":", 1)[1] for line in hex_block.strip().splitlines()))
    batch, events = decode_all(data)
    assert events == [] and len(batch) == 1
    header, line = text_block.strip().splitlines()
    assert header == TEXT_HEADER and format_text(batch.frame(0)) == line
    assert read_text([header, line]) == batch.frames()


# -- faults ---------------------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_resync_after_garbage_between_and_inside_frames(data: st.DataObject) -> None:
    originals = [frame(i, leds=data.draw(st.integers(0, 12))) for i in range(8)]
    stream = b""
    for f in originals:
        enc = encode_frame(f)
        stream += data.draw(st.binary(max_size=300))
        if data.draw(st.booleans()):  # garbage inside the frame
            cut = data.draw(st.integers(1, len(enc) - 1))
            enc = enc[:cut] + data.draw(st.binary(min_size=1, max_size=40)) + enc[cut:]
        stream += enc
    stream += encode_frame(frame(8, leds=3))
    expected = [f for f in [*originals, frame(8, leds=3)] if encode_frame(f) in stream]  # intact somewhere
    batch, events = decode_all(stream)
    assert batch.frames() == expected  # every intact frame, in order, and nothing invented
    numbers = [f.number for f in expected]
    assert sum(e.count for e in events if e.kind == EventKind.LOST) == numbers[-1] - numbers[0] + 1 - len(numbers)


def test_a_sync_word_inside_a_good_frame_is_never_looked_at() -> None:
    # samples whose bytes read `fa ce 01 2a 00 02`: the start of a plausible header inside the payload
    inner = Frame(9, 70_000, (samples([5, 1, 3], [0xA00, 0x2A, 7], [0xCEF, 0x020, 8]),))
    data = encode_frame(inner)
    assert b"\xfa\xce\x01\x2a\x00\x02" in data[HEADER + 1:]
    stream = encode_frame(frame(8, leds=2)) + data + encode_frame(frame(10, leds=2))
    assert decode_all(stream)[0].frames()[1] == inner and decode_all(stream)[1] == []
    decoder = Decoder()
    got = [f for i in range(len(stream)) for f in decoder.feed(stream[i:i + 1])]
    assert got[1] == inner and len(got) == 3 and decoder.pop_events() == []


def test_a_whole_frame_inside_another_frames_samples_is_not_a_frame() -> None:
    # a good frame whose bytes are placed two bytes into the samples of another: every fourth byte
    # of the payload is a seen sample's id (< 0x80), which this inner frame's bytes allow
    inner = encode_frame(Frame(9, 0x1234, (samples([1, 2], [0x345, 0x6], [0x7A7, 0x0B3]), samples([3], [8], [7]))))
    payload = np.frombuffer(b"\x01\x00" + inner, np.uint8).reshape(-1, 4).astype(np.int64)
    assert (payload[:, 0] < 0x80).all()
    u, v = payload[:, 1] | (payload[:, 2] & 0xF) << 8, payload[:, 2] >> 4 | payload[:, 3] << 4
    outer = Frame(8, 0x1000, (samples(payload[:, 0], u, v),))
    stream = encode_frame(outer) + encode_frame(frame(9, 0x2000, leds=4))
    assert inner in stream and decode_all(inner)[0].frames()[0].number == 9
    batch, events = decode_all(stream)
    assert batch.frames() == [outer, frame(9, 0x2000, leds=4)] and events == []
    decoder = Decoder()
    assert [f for i in range(len(stream)) for f in decoder.feed(stream[i:i + 1])] == batch.frames()


def test_the_baud_hint_comes_after_exactly_hint_after_bytes() -> None:
    junk = np.random.default_rng(4).integers(0, 0xFA, HINT_AFTER, dtype=np.uint8).tobytes()  # no sync word
    good = encode_frame(frame(0, leds=3))
    assert kinds(decode_all(junk[:-1] + good)[1]) == ["garbage"]
    assert kinds(decode_all(junk + good)[1]) == ["baud", "garbage"]
    assert kinds(decode_all(junk + junk + good)[1]) == ["baud", "garbage"]  # once a run
    again = encode_frame(frame(1, leds=3))
    assert kinds(decode_all(junk + good + junk + again)[1]) == ["baud", "garbage"] * 2


def test_a_frame_split_across_feeds_waits_for_the_rest() -> None:
    data = encode_frame(frame(1))
    decoder = Decoder()
    assert decoder.feed(data[:100]) == [] and decoder.pop_events() == []
    assert decoder.feed(data[100:]) == [frame(1)] and decoder.pop_events() == []


def test_truncated_frames() -> None:
    a, b, c = (encode_frame(frame(i)) for i in range(3))
    batch, events = decode_all(a + b[:100] + c)
    assert [f.number for f in batch.frames()] == [0, 2]
    assert kinds(events) == ["truncated", "lost"]
    assert events[0].offset == len(a) and events[0].frame_number == 1 and events[0].count == 100
    assert "cut short after 100 of 262 bytes" in events[0].message and "frame 1 lost" in events[1].message
    decoder = Decoder()
    assert decoder.feed(a + b[:100]) == [frame(0)] and decoder.pop_events() == []  # it may yet arrive
    assert decoder.close() == []
    (event,) = decoder.pop_events()
    assert event.kind == EventKind.TRUNCATED and "stream ended 100 of 262 bytes into frame 1" in event.message


def test_every_single_bit_error_drops_just_that_frame() -> None:
    a, b, c = (encode_frame(frame(i)) for i in range(3))
    for bit in range(8 * len(b)):
        bad = bytearray(b)
        bad[bit // 8] ^= 1 << bit % 8
        batch, events = decode_all(a + bad + c)
        assert [f.number for f in batch.frames()] == [0, 2], bit
        dropped = [e for e in events if e.kind != EventKind.LOST]
        assert len(dropped) == 1 and dropped[0].offset == len(a) and dropped[0].count == len(b), (bit, events)
        # past the sync word, version, length and layout a damaged frame is a CRC error; before, garbage
        assert dropped[0].kind == (EventKind.CRC if bit // 8 >= 6 and bit // 8 not in (18, 19) else EventKind.GARBAGE)
    bad = bytearray(b)
    bad[100] ^= 0xFF
    event = decode_all(a + bytes(bad) + c)[1][0]
    assert re.fullmatch(r"frame 1 at byte 262 failed its CRC check \(sent 0x[0-9A-F]{4}, computed 0x[0-9A-F]{4}\); "
                        r"dropped", event.message) and event.render().startswith("tracker:262: error[crc]: frame 1")


def test_skipped_and_repeated_frame_numbers() -> None:
    numbers = [0, 1, 2, 5, 6, 6, 7, 10, 11]
    batch, events = decode_all(b"".join(encode_frame(frame(n)) for n in numbers))
    assert [f.number for f in batch.frames()] == numbers  # a repeat is returned: the recorder decides
    assert [(e.kind.value, e.frame_number, e.count) for e in events] == [
        ("lost", 5, 2), ("duplicate", 6, 1), ("lost", 10, 2)]
    assert events[0].message == "frames 3..4 lost (2 frames) before frame 5"
    decoder = Decoder()
    decoder.feed(b"".join(encode_frame(frame(n)) for n in numbers))
    assert (decoder.stats.lost_frames, decoder.stats.duplicates, decoder.stats.frames) == (4, 1, 9)


def test_frame_numbers_wrap_and_rewind() -> None:
    top = 2**32 - 1
    numbers = [top - 1, top, 0, 1]
    assert decode_all(b"".join(encode_frame(frame(n, 10 * i)) for i, n in enumerate(numbers)))[1] == []
    events = decode_all(encode_frame(frame(top, 0)) + encode_frame(frame(2, 10)))[1]
    assert [(e.kind.value, e.count) for e in events] == [("lost", 2)] and "frames 0..1 lost" in events[0].message
    events = decode_all(b"".join(encode_frame(frame(n, 10 * n)) for n in (100, 101, 5)))[1]
    assert kinds(events) == ["rewind", "time"] and "went back from 101 to 5" in events[0].message


def test_timestamps() -> None:
    big = 2**64 - 1  # u64 microseconds never wrap in practice; the whole range still round-trips
    assert decode_all(encode_frame(frame(0, big)))[0].time_us.tolist() == [big]
    times = ((0, 5000), (1, 4000), (2, 4000), (3, 3999))  # equal is fine, one microsecond back is not
    batch, events = decode_all(b"".join(encode_frame(frame(n, t)) for n, t in times))
    assert kinds(events) == ["time", "time"] and len(batch) == 4
    assert events[0].message == "the timestamp went back from 5000us to 4000us at frame 1"


def test_wrong_protocol_version() -> None:
    a, b, c = (encode_frame(frame(i)) for i in range(3))
    batch, events = decode_all(a + with_version(b, 2) + c)
    assert [f.number for f in batch.frames()] == [0, 2] and kinds(events) == ["version", "lost"]
    assert events[0].message == ("the frame at byte 262 is protocol version 2; this decoder reads version 1 "
                                 "(frame skipped)")
    other = b"\xfa\xce\x07" + (40).to_bytes(2, "little") + bytes(range(33))  # another layout entirely
    batch, events = decode_all(a + with_version(other + b"\0\0", 7) + c)
    assert kinds(events) == ["version", "lost"] and "version 7" in events[0].message
    events = decode_all(with_version(b, 2) * 100)[1]  # 26 kB of good frames of another version: not a baud fault
    assert kinds(events) == ["version"] * 100


# -- streaming == offline -------------------------------------------------------------------------------------


def messy_stream() -> bytes:
    enc = [encode_frame(frame(i, leds=20)) for i in range(30)]
    bad = bytearray(enc[4])
    bad[50] ^= 0x10
    rng = np.random.default_rng(9)
    parts = [b"\x01\xfa", enc[0], enc[1], rng.bytes(77), enc[2], enc[2], enc[3], bytes(bad), enc[5][:60], enc[6],
             with_version(enc[7], 3), enc[8], b"\xfa\xce\x01", enc[9], enc[12], *enc[13:29], b"\xfa\xce\x01\x06",
             rng.bytes(HINT_AFTER + 10), enc[29], enc[0][:200]]
    return b"".join(parts)


def test_one_byte_at_a_time_gives_what_one_decode_gives() -> None:
    stream = messy_stream()
    batch, events = decode_all(stream)
    decoder, got = Decoder(), []
    for i in range(len(stream)):
        got += decoder.feed(stream[i:i + 1])
    got += decoder.close()
    assert got == batch.frames() and decoder.pop_events() == events
    assert {"garbage", "duplicate", "crc", "truncated", "version", "lost", "baud"} <= set(kinds(events))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 3000), max_size=30))
def test_any_split_gives_what_one_decode_gives(sizes: list[int]) -> None:
    stream = messy_stream()
    batch, events = decode_all(stream)
    decoder, got, at = Decoder(), [], 0
    for size in [*sizes, len(stream)]:
        got += decoder.feed(memoryview(stream)[at:at + size])
        at += size
    got += decoder.close()
    assert got == batch.frames() and decoder.pop_events() == events
    assert decoder.stats.bytes == len(stream) and decoder.stats.frames == len(batch)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_every_byte_is_accounted_for_once_however_it_arrives(data: st.DataObject) -> None:
    pieces = []
    for i in range(data.draw(st.integers(0, 10))):
        enc = encode_frame(frame(data.draw(st.integers(0, 5)), 1000 * i, leds=data.draw(st.integers(0, 6))))
        pieces.append(data.draw(st.sampled_from([
            enc, enc[:data.draw(st.integers(0, len(enc)))], with_version(enc, data.draw(st.integers(0, 255))),
            data.draw(st.binary(max_size=60)), b"\xfa\xce" + data.draw(st.binary(max_size=30))])))
    stream = b"".join(pieces)
    batch, events = decode_all(stream)
    counted = {EventKind.GARBAGE, EventKind.CRC, EventKind.TRUNCATED, EventKind.VERSION}
    good = sum(int(n) for n in 18 + batch.cameras + 4 * batch.counts.sum(1) + 2)
    assert good + sum(e.count for e in events if e.kind in counted) == len(stream)
    assert all(stream[o:o + 2] == b"\xfa\xce" for o in batch.offset.tolist())
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8)))
    decoder = Decoder()
    got = [f for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True) for f in decoder.feed(stream[a:b])]
    assert got + decoder.close() == batch.frames() and decoder.pop_events() == events


# -- baud mismatch --------------------------------------------------------------------------------------------


def test_the_uart_model_reads_the_right_baud_exactly() -> None:
    data = b"".join(encode_frame(frame(i)) for i in range(5))
    assert uart(data, BAUD, BAUD) == data
    assert uart(data, BAUD, int(BAUD * 1.02)) == data  # 2% off is still inside a UART's tolerance


@pytest.mark.parametrize("rx", [115_200, 230_400, 460_800, 1_000_000, 1_843_200])
def test_a_baud_mismatch_gives_the_baud_hint(rx: int) -> None:
    count = math.ceil(1.3 * HINT_AFTER * max(1, BAUD / rx) / 262)  # enough frames to read HINT_AFTER bytes
    data = uart(b"".join(encode_frame(frame(i)) for i in range(count)), BAUD, rx)
    assert len(data) > HINT_AFTER
    decoder = Decoder()
    frames_got = decoder.feed(data) + decoder.close()
    events = decoder.pop_events()
    assert frames_got == []
    hints = [e for e in events if e.kind == EventKind.BAUD]
    assert len(hints) == 1 and hints[0].message == "no valid frame in 8192 bytes: check the baud rate (expected 921600)"
    assert "set the port to 921600 baud, 8N1" in hints[0].hint and hints[0].level == "error"
    assert hints[0].render().startswith("tracker:0: error[baud]: no valid frame in 8192 bytes")


def test_random_bytes_and_text_give_the_baud_hint() -> None:
    events = decode_all(np.random.default_rng(2).bytes(20_000))[1]
    assert kinds(events) == ["baud", "garbage"] and events[1].count == 20_000
    text = "\n".join([TEXT_HEADER, *(format_text(frame(i)) for i in range(20))]).encode()
    (hint, _) = decode_all(text)[1]
    assert hint.kind == EventKind.BAUD and "look like text" in hint.hint


# -- the text form's errors, encoding limits, arrays ----------------------------------------------------------


@pytest.mark.parametrize(("line", "message"), [
    ("G 1 t=5us c0:", "column 1: a frame line reads"),
    ("F x t=5us c0:", "column 3: `x` is not a frame number"),
    ("F 4294967296 t=5us c0:", "not a frame number (0..4294967295)"),
    ("F 1 t=5 c0:", "column 5: `t=5` is not a time"),
    ("F 1 t=5us 3:(1,2)", "column 11: expected c0: before the first sample"),
    ("F 1 t=5us c0: 3:(1,2) c2:", "column 23: camera `c2:` is out of order (expected c1:)"),
    ("F 1 t=5us c0: 3:(1,2 c1:", "column 15: `3:(1,2` is not a camera"),
    ("F 1 t=5us c0: 300:(1,2)", "camera c0: id 300 is outside 0..127"),
    ("F 1 t=5us c0: 3:(4096,2)", "camera c0: u 4096 is outside 0..4095"),
    ("F 1 t=5us", "a frame has 1..8 cameras, not 0"),
])
def test_text_errors_name_the_column(line: str, message: str) -> None:
    with pytest.raises(ProtocolError, match=re.escape(message)):
        parse_text(line)


def test_read_text_checks_the_header() -> None:
    line = format_text(frame(4, leds=3))
    assert read_text(["# a comment", TEXT_HEADER, "", line]) == [frame(4, leds=3)]
    with pytest.raises(ProtocolError, match=r"t.txt:1: text form version 2 is not supported \(this is version 1\)"):
        read_text(["marionette-tracker 2", line], "t.txt")
    with pytest.raises(ProtocolError, match=r"<text>:1: expected the header `marionette-tracker 1`"):
        read_text([line])
    with pytest.raises(ProtocolError, match=r"<text>:2: column 1"):
        read_text([TEXT_HEADER, "nonsense"])


def test_what_the_wire_cannot_carry_is_refused() -> None:
    ok = samples([1], [2], [3])
    bad_unseen = np.zeros(1, SAMPLE)
    bad_unseen["u"] = 7
    for f, message in [(Frame(0, 0, ()), "1..8 cameras"), (Frame(0, 0, (ok,) * 9), "1..8 cameras"),
                       (Frame(2**32, 0, (ok,)), "does not fit"), (Frame(0, -1, (ok,)), "does not fit"),
                       (Frame(0, 0, (samples(np.arange(129) % 128, [0] * 129, [0] * 129),)), "at most 128"),
                       (Frame(0, 0, (ok, bad_unseen)), "camera 1: sample id 0 u 7 v 0 seen False"),
                       (Frame(0, 0, (np.zeros(3),)), "must be a SAMPLE array")]:
        with pytest.raises(ProtocolError, match=re.escape(message)):
            encode_frame(f)
    with pytest.raises(ProtocolError, match=r"v 5000 is outside 0\.\.4095"):
        samples([1], [2], [5000])


def test_codes_by_id_for_the_camera_module() -> None:
    codes = np.full((2, 5, 2), MISSING)
    codes[0, 1], codes[1, 4] = (100, 200), (4095, 0)
    f = Frame.from_codes(7, 99, codes)
    assert f.cameras[0]["seen"].tolist() == [False, True, False, False, False]
    batch = decode_all(encode_frame(f) + encode_frame(frame(8, cams=3, leds=2)))[0]
    out = batch.codes()
    assert out.shape == (2, 3, 128, 2) and out.dtype == np.int16
    assert out[0, 0, 1].tolist() == [100, 200] and out[0, 1, 4].tolist() == [4095, 0]
    assert (out[0] == MISSING).sum() == 2 * (3 * 128 - 2)  # everything else in frame 7 is missing
    second = frame(8, cams=3, leds=2)
    assert out[1, 2, 1].tolist() == ([int(second.cameras[2]["u"][1]), int(second.cameras[2]["v"][1])]
                                     if second.cameras[2]["seen"][1] else [MISSING, MISSING])


# -- speed (printed, not asserted) ----------------------------------------------------------------------------


def test_throughput(capsys: pytest.CaptureFixture[str]) -> None:
    template = [frame(i % 50) for i in range(50)]
    stream = b"".join(encode_frame(Frame(i, 1_000 + 8_333 * i, template[i % 50].cameras)) for i in range(10_000))
    best = min(_timed(lambda: decode_all(stream)) for _ in range(3))
    batch, events = decode_all(stream)
    assert len(batch) == 10_000 and events == []
    decoder, latency, cpu = Decoder(), [], []
    for i in range(0, 1_200 * 262, 262):
        start = time.thread_time()
        latency.append(_timed(lambda i=i: decoder.feed(stream[i:i + 262])))
        cpu.append(time.thread_time() - start)
    with capsys.disabled():
        print(f"\n  decode_all: 10,000 frames (30 LEDs x 2 cameras, {len(stream):,} bytes) in {best * 1e3:.1f} ms = "
              f"{10_000 / best:,.0f} frames/s ({len(stream) / best / 1e6:.0f} MB/s; the line carries 352 frames/s)")
        print(f"  live feed, one frame per call: p50 {np.percentile(latency, 50) * 1e3:.3f} ms, "
              f"p99 {np.percentile(latency, 99) * 1e3:.3f} ms wall, p99 {np.percentile(cpu, 99) * 1e3:.3f} ms CPU "
              f"(a frame every 8.333 ms at 120 Hz)")


def _timed(fn: object) -> float:
    start = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - start
