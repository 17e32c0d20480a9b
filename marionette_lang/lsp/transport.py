"""The wire under the server: Content-Length frames read so that no client can kill or wedge it.

pygls reads frames in `pygls.io_.run_async`, which trusts the header: it allocates whatever
Content-Length says (`100000000000` is a MemoryError, `2**64` an OverflowError), and a frame
whose length is wrong, negative or not a number leaves it reading bodies as headers for good.
Its JSON decoding runs inside `json.loads`'s object hook, so a request whose params do not fit
their type raises before any handler and is never answered. `FrameReader` replaces that loop's
reading and `MarionetteProtocol` its decoding; the messages then go through pygls's own
`handle_message` as before.
"""

from __future__ import annotations

import json
import logging
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, TYPE_CHECKING, Any

from pygls.exceptions import (
    JsonRpcException,
    JsonRpcInvalidParams,
    JsonRpcInvalidRequest,
    JsonRpcParseError,
)
from pygls.protocol import LanguageServerProtocol, default_converter

if TYPE_CHECKING:
    from cattrs import Converter  # pygls's converter type (cattrs comes with pygls)

MAX_CONTENT_LENGTH = 64 * 1024 * 1024  # a frame declaring more is dropped unread
MAX_HEADER_BYTES = 4096  # from `Content-Length:` to the blank line ending the headers
CHUNK = 1 << 16

HEADER = re.compile(rb"content-length:", re.IGNORECASE)
# `Content-Length:`, then a raw CR LF with no quote between: never part of a JSON text (raw control
# characters cannot sit in a JSON string, and the bare word cannot sit outside one), so a body that
# contains it is a frame cut short by the next one and the reader resynchronises there.
NEXT_FRAME = re.compile(rb'content-length:[^"\r\n]{0,64}\r\n', re.IGNORECASE)
# The start of such a header, at the end of what was read so far.
PARTIAL = re.compile(b"(?:" + b"|".join(re.escape(b"content-length:"[:n]) for n in range(1, 15))
                     + rb'|content-length:[^"\r\n]{0,64}\r?)\Z', re.IGNORECASE)
HEADER_LINE = re.compile(rb"[!-9;-~]+:[^\r\n]*\r\n")  # `Name: value`
DIGITS = re.compile(rb"[0-9]{1,20}")
OVERLAP = 96  # bytes scanned again when the buffer grows, so a header split between reads is found

logger = logging.getLogger(__name__)


@dataclass
class Frame:
    """One frame's body (None at the end of the stream) and what was wrong with the bytes before it."""

    body: bytes | None
    problems: list[str] = field(default_factory=list)


class FrameReader:
    """Frames from a byte stream, each body at most `MAX_CONTENT_LENGTH` bytes.

    A bad frame (a length that is not a number, negative, above the cap, too short or too long;
    a header block that never ends) is dropped and the reader resynchronises on the next
    `Content-Length:`; what it dropped is reported with the next frame. Blocking: run it off the
    event loop."""

    def __init__(self, stream: IO[bytes]) -> None:
        self.stream = stream
        self.buffer = bytearray()
        self.eof = False

    def _fill(self) -> bool:
        """Read what is there (at least one byte unless the stream ended); False at its end."""
        if self.eof:
            return False
        read1: Callable[[int], bytes] | None = getattr(self.stream, "read1", None)
        chunk = read1(CHUNK) if read1 is not None else self.stream.read(CHUNK)
        if not chunk:
            self.eof = True
            return False
        self.buffer += chunk
        return True

    def _header_start(self, problems: list[str]) -> bool:
        """Drop everything before the next `Content-Length:`; False if the stream ends first.

        Header lines just before it (`Content-Type: ...`, which may come first) and blank space
        between frames are dropped silently; anything else is reported."""
        dropped, scanned = 0, 0
        while (found := HEADER.search(self.buffer, max(0, scanned - OVERLAP))) is None:
            keep = OVERLAP  # a header may be split across reads: keep the tail, drop the rest
            if len(self.buffer) > keep:
                dropped += len(self.buffer) - keep
                del self.buffer[: len(self.buffer) - keep]
            scanned = len(self.buffer)
            if not self._fill():
                dropped += len(self.buffer.strip())
                self.buffer.clear()
                break
        if found is not None and found.start():
            dropped += len(_without_header_lines(bytes(self.buffer[: found.start()])).strip())
            del self.buffer[: found.start()]
        if dropped:
            problems.append(f"dropped {dropped} bytes that were not in a frame")
        return found is not None

    def _header_end(self) -> int | None:
        """Where the blank line ending the headers starts, reading up to `MAX_HEADER_BYTES`."""
        while (end := self.buffer.find(b"\r\n\r\n", 0, MAX_HEADER_BYTES + 4)) < 0:
            if len(self.buffer) >= MAX_HEADER_BYTES + 4 or not self._fill():
                return None
        return end

    def _body(self, length: int) -> bytes | None:
        """`length` bytes, or None (leaving the buffer at it) if the next frame's header starts first."""
        scanned = 0
        while True:
            found = NEXT_FRAME.search(self.buffer, max(0, scanned - OVERLAP))
            if found is not None and found.start() < length:
                del self.buffer[: found.start()]
                return None
            if len(self.buffer) >= length and not self._header_begun(length):
                body = bytes(self.buffer[:length])
                del self.buffer[:length]
                return body
            scanned = len(self.buffer)
            if not self._fill():
                return None

    def _header_begun(self, length: int) -> bool:
        """Whether what was read ends in the start of a header that began inside the body (a valid
        body ends in `}`, never in `Content-Le`): then the next read says if the frame was cut."""
        tail = PARTIAL.search(self.buffer, max(0, len(self.buffer) - OVERLAP))
        return tail is not None and tail.start() < length

    def next(self) -> Frame:
        """The next well-framed body, the bad frames before it dropped; None for its body at the end."""
        problems: list[str] = []
        while self._header_start(problems):
            end = self._header_end()
            if end is None:
                if self.eof:
                    break
                problems.append(f"a header block longer than {MAX_HEADER_BYTES} bytes: dropped")
                del self.buffer[: len(b"content-length:")]
                continue
            length, problem = content_length(bytes(self.buffer[:end]))
            if length is None:
                problems.append(f"{problem}: frame dropped")
                del self.buffer[: len(b"content-length:")]  # a later header in the block is found again
                continue
            del self.buffer[: end + 4]
            body = self._body(length)
            if body is not None:
                return Frame(body, problems)
            if self.eof:
                break
            problems.append(f"a frame declared {length} bytes but the next header came first: frame dropped")
        return Frame(None, problems)


def _without_header_lines(junk: bytes) -> bytes:
    """`junk` without the `Name: value` lines it ends with (headers before `Content-Length:`)."""
    while junk.endswith(b"\r\n"):
        cut = junk.rfind(b"\r\n", 0, len(junk) - 2)
        start = cut + 2 if cut >= 0 else 0
        if HEADER_LINE.fullmatch(junk, start) is None:
            break
        junk = junk[:start]
    return junk


def content_length(block: bytes) -> tuple[int | None, str]:
    """The length a header block (`Content-Length:` first, without the blank line) declares, or why none."""
    length: int | None = None
    for line in block.split(b"\r\n"):
        name, colon, value = line.partition(b":")
        if not colon:
            return None, f"a header line without a colon ({line[:40]!r})"
        if name.strip().lower() != b"content-length":
            continue  # Content-Type and any other header: nothing to do with framing
        value = value.strip()
        if length is not None:
            return None, "two Content-Length headers"
        if DIGITS.fullmatch(value) is None:
            return None, f"Content-Length {value[:40]!r} is not a length"
        length = int(value)
        if length > MAX_CONTENT_LENGTH:
            return None, f"Content-Length {length} is above the cap of {MAX_CONTENT_LENGTH} bytes"
    return length, ""


def strict_converter() -> Converter:
    """pygls's converter, except that a string, number or boolean must be one: cattrs would call
    `str(5)` for a uri given as 5 and `bool("no")` for a flag, answering a request that has no meaning."""
    converter = default_converter()
    for kind in (str, int, float, bool):
        converter.register_structure_hook(kind, _exactly(kind))
    return converter


def _exactly(kind: type) -> Callable[[Any, Any], Any]:
    def structure(value: Any, _: Any) -> Any:
        if type(value) is kind or (kind is float and type(value) is int):
            return value
        raise TypeError(f"expected {kind.__name__}, not {type(value).__name__}")

    return structure


class MarionetteProtocol(LanguageServerProtocol):
    """pygls's protocol, taking whole frames: every request that cannot be handled is answered.

    A body that is not JSON is answered ParseError (-32700, id null); JSON that is not a JSON-RPC
    2.0 message InvalidRequest (-32600); a request whose params do not fit the method's types
    (a missing field, a string for a number, a position of -1 or 2**31) InvalidParams (-32602), as
    is a request after `shutdown` (InvalidRequest). A notification cannot be answered: it is logged."""

    def receive(self, body: bytes) -> None:
        try:
            data = json.loads(body)
        except (ValueError, RecursionError) as exc:
            self.refuse(None, JsonRpcParseError(f"the frame's body is not JSON: {str(exc)[:200]}"))
            return
        message = self.decode(data)
        if message is not None:
            self.handle_message(message)

    def decode(self, data: Any) -> Any:
        """The typed message, or None when it was refused (answered if it was a request)."""
        if not isinstance(data, dict):
            kind = type(data).__name__
            return self.refuse(None, JsonRpcInvalidRequest(f"a message must be a JSON object, not {kind}"))
        msg_id, method = data.get("id"), data.get("method")
        if "id" in data and (isinstance(msg_id, bool) or not isinstance(msg_id, (int, str))):
            bad = JsonRpcInvalidRequest(f"a message id must be an integer or a string, not {str(msg_id)[:40]}")
            return self.refuse(None, bad)
        request = "id" in data and "method" in data
        answer = msg_id if request else None
        if data.get("jsonrpc") != "2.0":
            return self.refuse(answer, JsonRpcInvalidRequest('a message must say "jsonrpc": "2.0"'), request)
        if "method" in data and not isinstance(method, str):
            return self.refuse(answer, JsonRpcInvalidRequest("a message's method must be a string"), request)
        if "method" not in data and ("id" not in data or not ("result" in data or "error" in data)):
            return self.refuse(None, JsonRpcInvalidRequest("neither a request, a notification nor a response"), False)
        if data.get("params") is not None and not isinstance(data["params"], (dict, list)):
            return self.refuse(answer, JsonRpcInvalidParams("params must be an object or an array"), request)
        if self._shutdown and "method" in data and method != "exit":
            return self.refuse(answer, JsonRpcInvalidRequest("the server is shutting down"), request)
        try:
            return self.structure_message(data)
        except Exception as exc:  # pygls raises InvalidParams for a class that does not fit, else InternalError
            cause = exc.__cause__ if exc.__cause__ is not None else exc
            return self.refuse(answer, JsonRpcInvalidParams(f"params do not fit {method}: {_brief(cause)}"), request)

    def refuse(self, msg_id: int | str | None, error: JsonRpcException, answered: bool = True) -> None:
        """Answer with `error`, or only log it (a notification or a response cannot be answered)."""
        logger.warning("refused a message: %s (%s)", error.message, error.code)
        if answered:
            self._send_response(msg_id, error=error.to_response_error())  # type: ignore[arg-type]


def _brief(exc: BaseException) -> str:
    """A cattrs validation error's leaves, short enough for a client's log."""
    leaves: list[str] = []

    def walk(e: BaseException) -> None:
        subs = getattr(e, "exceptions", None)
        if subs:
            for sub in subs:
                walk(sub)
        else:
            note = "; ".join(str(n) for n in getattr(e, "__notes__", []))
            leaves.append(f"{e}" + (f" ({note})" if note else ""))

    walk(exc)
    return "; ".join(leaves)[:300] or type(exc).__name__
