"""Scanning a buffer of the tracker's bytes for frames, all at once: every candidate sync word,
each frame's header, length and CRC checked together, the good ones unpacked into flat arrays
(`FrameBatch`). `protocol_decode.Decoder` runs this scan over what has arrived and keeps the
stream's state (partial frames, lost and repeated numbers, events) between feeds.
"""

from __future__ import annotations

import binascii
from dataclasses import dataclass

import numpy as np

from marionette_lang.tracking.wire.protocol import (
    HEADER,
    MAX_CAMERAS,
    MAX_FRAME,
    MAX_SAMPLES,
    MISSING,
    SAMPLE,
    SYNC,
    VERSION,
    Frame,
)

# A candidate frame's status after the scan.
_INSANE, _WAIT, _CUT, _VALID, _BAD_CRC, _OTHER = range(6)
MIN_FRAME = 7  # the shortest frame of any version: sync word, version, length, CRC


@dataclass(frozen=True, eq=False)
class FrameBatch:
    """Many frames as flat arrays (cheap to build from a buffer). Frame i's samples are
    samples[first[i]:first[i + 1]], camera after camera, counts[i, c] of them each."""

    number: np.ndarray  # (F,) int64, 0..2**32-1
    time_us: np.ndarray  # (F,) uint64
    offset: np.ndarray  # (F,) int64: where each frame starts in the stream
    cameras: np.ndarray  # (F,) int64
    counts: np.ndarray  # (F, MAX_CAMERAS) int64, 0 past a frame's cameras
    samples: np.ndarray  # (S,) SAMPLE
    first: np.ndarray  # (F + 1,) int64

    def __len__(self) -> int:
        return len(self.number)

    def frame(self, i: int) -> Frame:
        at, cams = int(self.first[i]), []
        for n in self.counts[i, :self.cameras[i]].tolist():
            cams.append(self.samples[at:at + n])
            at += n
        return Frame(int(self.number[i]), int(self.time_us[i]), tuple(cams))

    def frames(self) -> list[Frame]:
        return [self.frame(i) for i in range(len(self))]

    def codes(self) -> np.ndarray:
        """(F, cameras, 128 ids, 2) int16 codes with MISSING where an id was unseen or not sent,
        the layout tracking.optics.camera.dequantize reads."""
        out = np.full((len(self), int(self.cameras.max(initial=1)), MAX_SAMPLES, 2), MISSING, np.int16)
        frame = np.repeat(np.arange(len(self)), self.first[1:] - self.first[:-1])
        cam = np.repeat(np.tile(np.arange(MAX_CAMERAS), len(self)), self.counts.ravel())
        s = self.samples[self.samples["seen"]]
        out[frame[self.samples["seen"]], cam[self.samples["seen"]], s["id"]] = np.stack([s["u"], s["v"]], -1)
        return out


def _classify(b: np.ndarray, starts: np.ndarray, final: bool) -> dict[str, np.ndarray]:
    """Status, claimed length and header fields of every sync candidate at once. Checks use only
    the bytes present, so a live candidate waits rather than being judged on half a header."""
    have = len(b) - starts
    at = b.take(starts[:, None] + np.arange(HEADER + MAX_CAMERAS), mode="clip")  # past the end: masked by have
    version, cams = at[:, 2].astype(np.int64), at[:, 5].astype(np.int64)
    length = at[:, 3] | at[:, 4].astype(np.int64) << 8
    slot = np.arange(MAX_CAMERAS)
    counts = np.where(slot < cams[:, None], at[:, HEADER:], 0).astype(np.int64)
    known = slot < np.minimum(cams, have - HEADER)[:, None]
    heads = have >= HEADER + cams
    v1 = (version == VERSION) & (have >= 3)
    bad_v1 = ((have >= 5) & ((length < HEADER + 3) | (length > MAX_FRAME))) | (
        (have >= 6) & ((cams < 1) | (cams > MAX_CAMERAS))) | (known & (counts > MAX_SAMPLES)).any(1) | (
        heads & (length != HEADER + cams + 4 * counts.sum(1) + 2))
    sane = np.where(v1, ~bad_v1, (have < 5) | ((length >= MIN_FRAME) & (length <= MAX_FRAME)))
    complete = sane & (have >= 5) & (have >= length) & (~v1 | heads)
    status = np.full(len(starts), _INSANE)
    status[sane & ~complete] = (_CUT if final else _WAIT)
    if final:
        status[sane & ~complete & ~v1] = _INSANE
    sent, computed = np.zeros(len(starts), np.int64), np.zeros(len(starts), np.int64)
    mv, whole = memoryview(b), np.flatnonzero(complete)
    ends = (starts[whole] + length[whole]).tolist()
    computed[whole] = [binascii.crc_hqx(mv[s:e - 2], 0xFFFF) for s, e in zip(starts[whole].tolist(), ends, strict=True)]
    sent[whole] = [mv[e - 2] << 8 | mv[e - 1] for e in ends]
    ok = complete & (sent == computed)
    status[ok] = np.where(v1[ok], _VALID, _OTHER)
    status[complete & ~ok] = np.where(v1[complete & ~ok], _BAD_CRC, _INSANE)
    number = np.ascontiguousarray(at[:, 6:10]).view("<u4")[:, 0].astype(np.int64)
    time_us = np.ascontiguousarray(at[:, 10:18]).view("<u8")[:, 0]
    number[have < 10] = -1
    return {"pos": starts, "status": status, "length": length, "version": version, "cams": cams,
            "counts": counts, "number": number, "time_us": time_us, "sent": sent, "computed": computed}


def _scan(b: np.ndarray, final: bool) -> tuple[dict[str, np.ndarray], int, int]:
    """The candidates that count, left to right; how far the bytes are resolved; and how long the
    unresolved rest must grow before a new scan can decide anything more.

    Version 1 candidates first, on their own: a valid frame hides the candidates inside it, a failed
    one does not (the scan moves on one byte), and one still arriving stops the scan. Then the other
    versions' candidates, which never hide or hold back a version 1 frame: a chance `fa ce 02 ...`
    header in garbage claims up to 4,124 bytes, and the good frames arriving inside that span are
    taken as they complete, the header counted as garbage. One that is whole and passes its CRC
    with no version 1 frame inside is a frame of that version; one still arriving with none
    inside yet waits, with nothing taken after it."""
    resolved = len(b) - (0 if final or not len(b) or b[-1] != SYNC[0] else 1)
    starts = np.flatnonzero((b[:-1] == SYNC[0]) & (b[1:] == SYNC[1]))
    if not len(starts):
        return _NO_ITEMS, resolved, 0
    c = _classify(b, starts, final)
    status, pos, length, cams = c["status"], c["pos"], c["length"], c["cams"]
    v1, live = c["version"] == VERSION, c["status"] != _INSANE
    keep, taken = [], []  # candidates that count; the version 1 frames among them
    cursor, wait, need = 0, -1, 0
    one = np.flatnonzero(live & v1)
    for k, s, st, n in zip(one.tolist(), *(a[one].tolist() for a in (pos, status, length)), strict=True):
        if s < cursor:
            continue
        if st == _WAIT:  # a whole header tells how long the frame is; with half a header, one byte may
            wait, need = k, n if len(b) - s >= HEADER + cams[k] else len(b) - s + 1
            break
        keep.append(k)
        if st == _VALID:
            taken.append(k)
            cursor = s + n
    stop = int(pos[wait]) if wait >= 0 else len(b) + 1  # nothing from here on is decided yet
    first = pos[taken]
    ends = first + length[taken]
    others: list[tuple[int, int]] = []  # other versions' frames taken
    cursor = 0
    for k in np.flatnonzero(live & ~v1).tolist():
        s, st, n = int(pos[k]), int(status[k]), int(length[k])
        if s >= stop:
            break
        i = int(np.searchsorted(first, s, side="right"))  # version 1 frames starting at or before s
        if s < cursor or (i and s < ends[i - 1]):
            continue  # inside a frame taken: never looked at
        if i < len(first) and len(b) - s >= 5 and first[i] < s + n:
            continue  # a version 1 frame taken inside its span: a chance header, garbage
        if len(b) - s < 5:  # half a header: one byte may tell
            need, stop = len(b) - s + 1, s
            break
        if s + n > stop:  # a version 1 candidate still arriving inside its span decides it
            need, stop = stop - s + need, s
            break
        if st == _WAIT:  # nothing inside it yet: it waits for its end (or for a frame inside)
            need, stop = n, s
            break
        keep.append(k)
        others.append((s, s + n))
        cursor = s + n
    kept = np.array(sorted(keep) if others else keep, np.int64)
    if len(kept) and others:  # a failed version 1 candidate inside another version's frame: never looked at
        o = np.array(others, np.int64)
        j = np.searchsorted(o[:, 0], pos[kept], side="right") - 1
        inside = (j >= 0) & (pos[kept] > o[np.maximum(j, 0), 0]) & (pos[kept] < o[np.maximum(j, 0), 1])
        kept = kept[~inside]
    kept = kept[pos[kept] < stop]
    resolved = stop if stop <= len(b) else max([resolved, *ends[-1:].tolist(), *(e for _, e in others[-1:])])
    return {key: value[kept] for key, value in c.items()}, resolved, need


def _unpack(b: np.ndarray, items: dict[str, np.ndarray], base: int) -> FrameBatch:
    """The valid frames' samples, one gather per layout (a steady stream has one layout)."""
    if not len(items["pos"]):
        return _NO_FRAMES
    v = items["status"] == _VALID
    pos, cams, counts = items["pos"][v], items["cams"][v], items["counts"][v]
    first = np.concatenate([[0], np.cumsum(counts.sum(1))])
    out = np.zeros(int(first[-1]), SAMPLE)
    keys = np.concatenate([cams[:, None], counts], 1)
    if len(keys) and (keys == keys[0]).all():
        groups, inverse = keys[:1], np.zeros(len(keys), np.int64)
    else:
        groups, inverse = np.unique(keys, axis=0, return_inverse=True)
    for g, key in enumerate(groups):
        idx, n = np.flatnonzero(inverse.reshape(-1) == g), int(key[1:].sum())
        if n == 0:
            continue
        rows = pos[idx] + HEADER + key[0]
        if len(idx) > 64:  # a view of every window: then only the rows are copied, not an index per byte
            words = np.lib.stride_tricks.sliding_window_view(b, 4 * n)[rows].view("<u4").reshape(-1)
        else:
            words = b[rows[:, None] + np.arange(4 * n)].view("<u4").reshape(-1)
        seen = (words & 0x80) == 0
        part = np.empty(len(words), SAMPLE)
        part["id"], part["seen"] = words & 0x7F, seen
        part["u"], part["v"] = np.where(seen, words >> 8 & 0xFFF, 0), np.where(seen, words >> 20, 0)
        if len(groups) == 1:
            out = part
        else:
            out[(first[idx][:, None] + np.arange(n)).reshape(-1)] = part
    out.flags.writeable = False
    return FrameBatch(items["number"][v], items["time_us"][v], pos + base, cams, counts, out, first)


_NO_ITEMS = _classify(np.zeros(0, np.uint8), np.zeros(0, np.int64), False)
_NO_FRAMES = FrameBatch(*(np.zeros(0, t) for t in (np.int64, np.uint64, np.int64, np.int64)),
                        np.zeros((0, MAX_CAMERAS), np.int64), np.zeros(0, SAMPLE), np.zeros(1, np.int64))
