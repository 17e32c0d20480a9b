"""Reading BVH files: the hierarchy by a small tokenizer, the motion block in bulk with numpy.

The hierarchy is a few hundred tokens, read one by one so every problem can name its line and
column. The motion block is most of the file (a million numbers for a long take), so it is
never split into Python strings: one pass over its bytes finds every value's start and line,
which checks the per-line value counts, and `np.fromstring` converts all values in one C call.
Only when that fails does a slow path look for the offending token, to name it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from marionette_lang.core.diagnostics import Diagnostic, Span
from marionette_lang.core.names import did_you_mean

CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
MAX_JOINTS = 10_000
MAX_FRAMES = 10_000_000  # the take format's limit
MIN_RATE, MAX_RATE = 0.001, 100_000.0  # fps, as a scene allows (E053)
_CANONICAL = {c.upper(): c for c in CHANNELS}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_NONFINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.I)
_TOKEN = re.compile(r"\S+")
_DECIMAL = "write a decimal number, such as -12.5 or 3.2e-4"
_ONCE = "a joint's block holds one OFFSET, at most one CHANNELS line and at most one End Site"
Vec3 = tuple[float, float, float]


class BvhError(Exception):
    """Bad BVH input: located diagnostics (the caller renders them with the file's text)."""

    def __init__(self, diagnostics: list[Diagnostic]):
        super().__init__("; ".join(d.message for d in diagnostics))
        self.diagnostics = diagnostics


@dataclass(frozen=True)
class Joint:
    name: str
    parent: int  # index into Bvh.joints, -1 for the root
    offset: Vec3
    channels: tuple[str, ...]  # canonical names (`Zrotation`), in the file's order
    column: int  # the motion column of the first channel
    end_site: Vec3 | None
    span: Span  # the joint's name, for diagnostics


@dataclass(frozen=True, eq=False)
class Bvh:
    path: str
    joints: tuple[Joint, ...]  # file order: parents before children
    frame_time: float  # seconds
    motion: np.ndarray  # (F, C) float64, the channels in file order
    frame_lines: np.ndarray  # (F,) the 1-based line of each frame, for diagnostics

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time


@dataclass(frozen=True)
class _Tok:
    text: str
    line: int
    col: int
    end: int  # offset just past the token


class _Reader:
    """Tokens of the hierarchy with their lines and columns; stops wherever the caller stops."""

    def __init__(self, text: str, path: str):
        self.text, self.path = text, path
        self._it = _TOKEN.finditer(text)
        self._peeked: _Tok | None = None
        self._line, self._last = 1, 0
        self.taken: _Tok | None = None  # the last token consumed, where the end of the file is shown

    def peek(self) -> _Tok | None:
        if self._peeked is None:
            m = next(self._it, None)
            if m is None:
                return None
            self._line += self.text.count("\n", self._last, m.start())
            self._last = m.start()
            col = m.start() - self.text.rfind("\n", 0, m.start())
            self._peeked = _Tok(m.group(), self._line, col, m.end())
        return self._peeked

    def next(self, what: str) -> _Tok:
        tok = self.peek()
        if tok is None:
            raise self.error("E101", f"the file ends where {what} should follow", None,
                             "the file is truncated: re-export it")
        self._peeked = None
        self.taken = tok
        return tok

    def expect(self, word: str, hint: str | None = None) -> _Tok:
        tok = self.next(f"`{word}`")
        if tok.text.upper() != word.upper():
            raise self.error("E101", f"expected `{word}`, found `{tok.text}`", tok, hint)
        return tok

    def number(self, what: str) -> float:
        tok = self.next(what)
        if _NONFINITE.fullmatch(tok.text):
            raise self.error("E102", f"{what} is `{tok.text}`, not a finite number", tok, _DECIMAL)
        if not _NUMBER.fullmatch(tok.text):
            raise self.error("E102", f"{what} should be a number, not `{tok.text}`", tok, _DECIMAL)
        return float(tok.text)

    def span(self, tok: _Tok | None) -> Span:
        if tok is None:  # the end of the file: just after its last token
            last = self.taken or _Tok("", 1, 1, 0)
            col = last.col + len(last.text)
            return Span(self.path, last.line, col, last.line, col + 1)
        return Span(self.path, tok.line, tok.col, tok.line, tok.col + len(tok.text))

    def error(self, code: str, message: str, tok: _Tok | None, hint: str | None = None) -> BvhError:
        return BvhError([Diagnostic("error", code, message, self.span(tok), hint)])


@dataclass
class _Open:
    """A joint while its block is being read."""

    name: str
    parent: int
    tok: _Tok
    offset: Vec3 | None = None
    channels: tuple[str, ...] | None = None
    end_site: Vec3 | None = None


def newlines(data: bytes) -> bytes:
    """Every line break a newline, offsets kept: a lone CR (old Mac files) becomes LF, a UTF-8 byte
    order mark three spaces (so columns keep their bytes)."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = b"   " + data[3:]
    if data.count(b"\r") != data.count(b"\r\n"):
        data = re.sub(rb"\r(?!\n)", b"\n", data)
    return data


def decode(data: bytes) -> str:
    """The text as the parser reads it, for showing the lines of diagnostics."""
    return _decode(newlines(data))[0]


def _decode(data: bytes) -> tuple[str, str]:
    """The text and its encoding: UTF-8, or Latin-1 (one character per byte) when it is not valid UTF-8."""
    try:
        return data.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        return data.decode("latin-1"), "latin-1"


def parse_bvh(data: bytes, path: str) -> Bvh:
    """Parse a whole BVH file; raises BvhError with located diagnostics."""
    data = newlines(data)
    text, encoding = _decode(data)
    r = _Reader(text, path)
    r.expect("HIERARCHY", "a BVH file starts with HIERARCHY")
    joints = _hierarchy(r)
    frames_tok = r.expect("Frames:")
    count_tok = r.next("the frame count")
    if not re.fullmatch(r"\+?\d+", count_tok.text):
        raise r.error("E105", f"`Frames:` should be a whole number, not `{count_tok.text}`", count_tok,
                      "`Frames: N` counts the motion lines that follow")
    frames = int(count_tok.text)
    if frames == 0:
        raise r.error("E105", "`Frames: 0`: the file holds no motion", count_tok,
                      "a take needs at least one frame")
    r.expect("Frame")
    r.expect("Time:")
    time_tok = r.peek()
    frame_time = r.number("the frame time")
    assert time_tok is not None
    if not 1.0 / MAX_RATE <= frame_time <= 1.0 / MIN_RATE:
        raise r.error("E105", f"`Frame Time: {time_tok.text}` is not a rate from {MIN_RATE:g} to {MAX_RATE:g} fps",
                      time_tok, "the frame time is seconds per frame, such as 0.0333333 for 30 fps")
    start = text.find("\n", time_tok.end)
    start = len(text) if start < 0 else start + 1
    start = len(text[:start].encode(encoding))  # where the motion block starts in the bytes
    after = r.peek()
    if after is not None and after.line == time_tok.line:
        raise r.error("E101", f"unexpected `{after.text}` after the frame time", after,
                      "each frame's values go on a line of their own")
    columns = sum(len(j.channels) for j in joints)
    if columns == 0:
        raise r.error("E103", "no joint has channels, so the file holds no motion", frames_tok,
                      "give the joints `CHANNELS` lines, such as `CHANNELS 3 Zrotation Xrotation Yrotation`")
    motion, lines = _motion(r, data, start, time_tok.line + 1, frames, columns, joints, count_tok)
    return Bvh(path, joints, frame_time, motion, lines)


def _hierarchy(r: _Reader) -> tuple[Joint, ...]:
    root_tok = r.expect("ROOT", "the hierarchy starts with `ROOT name`")
    done: list[_Open] = []
    stack: list[int] = []  # indices into `done` of the joints whose blocks are open
    tok: _Tok | None = root_tok
    while True:
        word = tok.text.upper() if tok is not None else ""
        if word in ("ROOT", "JOINT") and tok is not None:
            if word == "ROOT" and done:
                raise r.error("E110", "a second ROOT: files with several skeletons are not supported", tok,
                              "split the file into one BVH per skeleton")
            name = _name(r, tok)
            if len(done) >= MAX_JOINTS:
                raise r.error("E110", f"more than {MAX_JOINTS:,} joints", tok, "is this really one skeleton?")
            done.append(_Open(name, stack[-1] if stack else -1, tok))
            r.expect("{")
            stack.append(len(done) - 1)
        elif word == "END" and tok is not None:
            r.expect("Site")
            r.expect("{")
            joint = done[stack[-1]]
            if joint.end_site is not None:
                raise r.error("E101", f"joint `{joint.name}` has a second End Site", tok, _ONCE)
            r.expect("OFFSET", "an End Site holds one `OFFSET x y z`")
            joint.end_site = _vec(r, f"the End Site of `{joint.name}`")
            r.expect("}")
        elif word == "OFFSET":
            joint = done[stack[-1]]
            if joint.offset is not None:
                raise r.error("E101", f"joint `{joint.name}` has a second OFFSET", tok, _ONCE)
            joint.offset = _vec(r, f"the OFFSET of `{joint.name}`")
        elif word == "CHANNELS" and tok is not None:
            joint = done[stack[-1]]
            if joint.channels is not None:
                raise r.error("E103", f"joint `{joint.name}` has a second CHANNELS line", tok, _ONCE)
            joint.channels = _channels(r, joint.name)
        elif word == "}" and tok is not None:
            joint = done[stack.pop()]
            if joint.offset is None:
                raise r.error("E101", f"joint `{joint.name}` has no OFFSET", tok,
                              "every ROOT and JOINT block holds `OFFSET x y z`")
            if not stack:
                break
        elif tok is None:
            open_name = done[stack[-1]].name
            raise r.error("E101", f"the file ends inside the block of joint `{open_name}`", None,
                          "the file is truncated: re-export it")
        else:
            known = ["JOINT", "End Site", "OFFSET", "CHANNELS", "}"]
            raise r.error("E101", f"unexpected `{tok.text}` in the block of joint `{done[stack[-1]].name}`", tok,
                          did_you_mean(tok.text, known) or "expected " + ", ".join(f"`{k}`" for k in known))
        tok = r.peek()
        if tok is not None:
            r.next("")
    nxt = r.peek()
    if nxt is not None and nxt.text.upper() == "ROOT":
        raise r.error("E110", "a second ROOT: files with several skeletons are not supported", nxt,
                      "split the file into one BVH per skeleton")
    r.expect("MOTION", "the hierarchy is followed by MOTION, `Frames:` and `Frame Time:`")
    out: list[Joint] = []
    column = 0
    for j in done:
        channels = j.channels or ()
        assert j.offset is not None
        out.append(Joint(j.name, j.parent, j.offset, channels, column, j.end_site, r.span(j.tok)))
        column += len(channels)
    return tuple(out)


def _name(r: _Reader, keyword: _Tok) -> str:
    """A joint's name: the rest of its line up to `{` (some exporters put spaces in names)."""
    parts: list[str] = []
    while (tok := r.peek()) is not None and tok.line == keyword.line and tok.text != "{":
        parts.append(r.next("").text)
    if not parts:
        raise r.error("E101", f"`{keyword.text}` without a name", keyword, f"write `{keyword.text} name`")
    return " ".join(parts)


def _vec(r: _Reader, what: str) -> Vec3:
    return r.number(what), r.number(what), r.number(what)


def _channels(r: _Reader, joint: str) -> tuple[str, ...]:
    count_tok = r.next("the channel count")
    if not re.fullmatch(r"\d+", count_tok.text) or int(count_tok.text) > 6:
        raise r.error("E103", f"`CHANNELS {count_tok.text}` of joint `{joint}`: the count is 0 to 6", count_tok,
                      "a joint has 3 rotation channels (`CHANNELS 3 Zrotation Xrotation Yrotation`); "
                      "the root usually 6, its 3 positions first")
    out: list[str] = []
    for _ in range(int(count_tok.text)):
        tok = r.peek()
        name = _CANONICAL.get(tok.text.upper()) if tok is not None else None
        if tok is None or (name is None and (tok.line != count_tok.line or tok.text in ("{", "}"))):
            raise r.error("E103", f"`CHANNELS {count_tok.text}` of joint `{joint}` names {len(out)} channel(s)",
                          count_tok, "the count must match the channel names that follow")
        r.next("")
        if name is None:
            raise r.error("E103", f"unknown channel `{tok.text}` of joint `{joint}`", tok,
                          did_you_mean(tok.text, CHANNELS) or "channels are " + ", ".join(CHANNELS))
        if name in out:
            raise r.error("E103", f"channel `{name}` twice in joint `{joint}`", tok, "name each channel once")
        out.append(name)
    return tuple(out)


def _motion(r: _Reader, data: bytes, start: int, first_line: int, frames: int, columns: int,
            joints: tuple[Joint, ...], count_tok: _Tok) -> tuple[np.ndarray, np.ndarray]:
    """(F, C) values and each frame's line, all values checked finite."""
    if frames > MAX_FRAMES:
        most = (len(data) - start + 1) // (2 * columns)  # each value takes a character and a separator
        raise r.error("E106", f"`Frames: {frames:,}` is over the limit of {MAX_FRAMES:,} frames (this file can "
                      f"hold at most {most:,} frames of {columns} values)", count_tok,
                      "the file is damaged, or `Frames:` is wrong")
    u = np.frombuffer(data, dtype=np.uint8, offset=start)
    space = (u == 32) | ((u >= 9) & (u <= 13))
    starts = np.flatnonzero(~space & np.concatenate(([True], space[:-1])))
    newlines = np.flatnonzero(u == 10)
    line_of = np.searchsorted(newlines, starts, side="right")  # 0-based line within the block
    counts = np.bincount(line_of)
    used = np.flatnonzero(counts)
    diags: list[Diagnostic] = []

    def at(line: int, col: int = 1, width: int = 1) -> Span:
        return Span(r.path, first_line + line, col, first_line + line, col + width)

    def line_end(line: int) -> int:
        return int(newlines[line]) if line < len(newlines) else len(u)

    line_start = np.concatenate(([0], newlines + 1))
    for line in used[:frames][counts[used[:frames]] != columns][:10].tolist():
        last = line == used[-1] and len(used) <= frames and counts[line] < columns
        diags.append(Diagnostic("error", "E107", f"line {first_line + line} holds {counts[line]} values; "
                                f"each frame has {columns} channels", at(line, 1, line_end(line) - line_start[line]),
                                "the file is truncated: re-export it" if last else
                                "every frame is one line with a value for each channel, in hierarchy order"))
    if len(used) < frames:
        last = int(used[-1]) if len(used) else 0
        where = at(last, 1, line_end(last) - int(line_start[last])) if len(used) else r.span(count_tok)
        diags.append(Diagnostic("error", "E108", f"the motion ends after {len(used)} of the {frames:,} frames that "
                                "`Frames:` announces", where, "the file is truncated, or `Frames:` is wrong"))
    elif len(used) > frames:
        extra = int(used[frames])
        diags.append(Diagnostic("error", "E108", f"line {first_line + extra} is frame {frames + 1}, but `Frames:` "
                                f"announces {frames:,}", at(extra, 1, line_end(extra) - line_start[extra]),
                                f"set `Frames: {len(used)}`, or remove the extra lines"))
    if diags:
        raise BvhError(diags)
    body = data[start + int(line_start[used[0]]): start + line_end(int(used[frames - 1]))]
    try:
        values = np.fromstring(body, dtype=np.float64, sep=" ")
    except ValueError:
        values = np.empty(0)
    if values.size != frames * columns:  # some token is not a number (or is two glued together)
        raise BvhError([_bad_token(r, data, start, starts, line_of, line_start, first_line)])
    values = values.reshape(frames, columns)
    bad = ~np.isfinite(values)
    if bad.any():
        f, c = (int(v) for v in np.argwhere(bad)[0])
        k = int(np.searchsorted(starts, line_start[used[0]])) + f * columns + c
        line = int(line_of[k])
        col = int(starts[k] - line_start[line]) + 1
        width = int(np.argmax(np.append(space[starts[k]:], True)))
        joint = next(j for j in reversed(joints) if j.column <= c)
        diags.append(Diagnostic("error", "E109", f"frame {f} (counted from 0) holds {values[f, c]} for `{joint.name}` "
                                f"{joint.channels[c - joint.column]} ({int(bad.sum())} value(s) not finite)",
                                at(line, col, width), "every channel value must be a finite number"))
        raise BvhError(diags)
    return values, first_line + used[:frames]


def _bad_token(r: _Reader, data: bytes, start: int, starts: np.ndarray, line_of: np.ndarray,
               line_start: np.ndarray, first_line: int) -> Diagnostic:
    """The error path only: find the first value that does not read as a number."""
    for m in re.finditer(rb"\S+", data[start:]):
        tok = m.group().decode("latin-1")
        if not (_NUMBER.fullmatch(tok) or _NONFINITE.fullmatch(tok)):
            k = int(np.searchsorted(starts, m.start()))
            line = int(line_of[k])
            col = m.start() - int(line_start[line]) + 1
            return Diagnostic("error", "E109", f"`{tok}` is not a number",
                              Span(r.path, first_line + line, col, first_line + line, col + len(tok)),
                              "motion values are decimal numbers such as -12.5 or 3.2e-4, separated by spaces")
    raise AssertionError("np.fromstring rejected numbers that all read as numbers")
