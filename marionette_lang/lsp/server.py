"""The pygls server: document sync, diagnostics, formatting, hover and go-to-definition."""

from __future__ import annotations

import asyncio
import logging
import os
import queue
import sys
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, NoReturn, TypeVar

from lsprotocol import types
from pygls.io_ import StdoutWriter
from pygls.lsp.server import LanguageServer
from pygls.workspace.position_codec import PositionCodec

from marionette_lang import __version__
from marionette_lang.core.diagnostics import Span
from marionette_lang.core.ir import RecordingProcessor
from marionette_lang.lsp.checks import check, to_lsp
from marionette_lang.lsp.hover import hover
from marionette_lang.lsp.positions import document_path, from_position, lines_of, shown_file, span_uri, to_range
from marionette_lang.lsp.stale import LineMap
from marionette_lang.lsp.symbols import Index, Ref
from marionette_lang.lsp.transport import FrameReader, MarionetteProtocol, strict_converter

T = TypeVar("T")
logger = logging.getLogger(__name__)


@dataclass
class Parsed:
    """A document's last version that parsed: its text, the files its check read, and the index of
    that check; None once one of those other files was edited (made again when asked for)."""

    text: str
    reads: set[Path]
    index: Index | None


@dataclass(frozen=True)
class Checked:
    """A check as the event loop takes it: everything slow (compile, index, LSP diagnostics) made."""

    reads: set[Path]
    index: Index | None
    parsed: bool  # the document itself had no syntax error
    items: list[types.Diagnostic]


def check_document(path: Path, text: str, overlay: dict[Path, str], codec: PositionCodec, allow_outside_root: bool,
                   recordings: Mapping[str, RecordingProcessor]) -> Checked:
    """Compile, index and convert one buffer: the whole of a check, on its document's lane."""
    diags, compiled = check(path, overlay, allow_outside_root, recordings)
    reads = {shown_file(shown).resolve() for shown in diags.sources}
    index = Index(path, compiled) if compiled is not None else None
    parsed = index is not None and not any(d.code == "E001" and d.span is not None
                                           and shown_file(d.span.path).resolve() == path for d in diags.items)
    return Checked(reads, index, parsed, to_lsp(diags, path, text, codec))


def check_old_text(path: Path, overlay: dict[Path, str], allow_outside_root: bool,
                   recordings: Mapping[str, RecordingProcessor]) -> tuple[set[Path], Index] | None:
    """The index of a buffer's last version that parsed, checked with the other buffers of now."""
    diags, compiled = check(path, overlay, allow_outside_root, recordings)
    if compiled is None:
        return None
    return {shown_file(shown).resolve() for shown in diags.sources}, Index(path, compiled)


class Lane:
    """One document's jobs, run one at a time on a daemon thread of its own.

    A job that takes long (a hostile 10 MB buffer) or never ends (a read that blocks) holds up
    only its own document, and cannot keep the process alive at exit. A job cancelled before it
    starts (its check superseded by a newer version) is skipped, so the newest version wins."""

    def __init__(self, name: str) -> None:
        self.jobs: queue.SimpleQueue[tuple[Future[Any], Callable[[], Any]] | None] = queue.SimpleQueue()
        threading.Thread(target=self._run, name=f"marionette-lane {name}", daemon=True).start()

    def submit(self, job: Callable[[], T]) -> asyncio.Future[T]:
        future: Future[T] = Future()
        self.jobs.put((future, job))
        return asyncio.wrap_future(future)  # cancelling this cancels the job unless it has started

    def close(self) -> None:
        self.jobs.put(None)

    def _run(self) -> None:
        while (item := self.jobs.get()) is not None:
            future, job = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(job())
            except BaseException as exc:  # the awaiting handler reports it
                future.set_exception(exc)


class MarionetteServer(LanguageServer):
    """Checks run off the event loop, each document on its own lane; a result older than its
    buffer is dropped.

    Hover and go-to-definition answer from the compilation of the document's latest check (an
    `Index` over it, built on the lane with the check), waiting for a check still running: a
    lookup compiles nothing itself, and runs on the document's lane too."""

    def __init__(self) -> None:
        super().__init__("marionette", __version__, protocol_cls=MarionetteProtocol,
                         converter_factory=strict_converter)
        self.lanes: dict[str, Lane] = {}
        self.pending: dict[str, asyncio.Future[None]] = {}
        self.generation = 0  # bumped by every edit
        self.indexes: dict[str, Index | None] = {}  # per document, its latest check's (None: the compiler failed)
        self.parsed: dict[str, Parsed] = {}  # per document, its last version that parsed
        self.reads: dict[str, set[Path]] = {}  # per document, the files its last check read
        self.allow_outside_root = False  # `marionette lsp --allow-outside-root`
        self.recordings: Mapping[str, RecordingProcessor] = {}  # the compiler's processors for recorded takes

    def start_io(self, stdin: BinaryIO | None = None, stdout: BinaryIO | None = None) -> None:
        """pygls's `start_io` with its frame loop (`pygls.io_.run_async`) replaced by `_serve`,
        which reads through `transport.FrameReader` and decodes through `MarionetteProtocol`."""
        self._stop_event = threading.Event()
        self.protocol.set_writer(StdoutWriter(stdout or sys.stdout.buffer))
        try:
            asyncio.run(self._serve(FrameReader(stdin or sys.stdin.buffer)))
        except BrokenPipeError:
            logger.error("the client closed the connection: shutting down")
        except (KeyboardInterrupt, SystemExit):  # `exit` ends the server with SystemExit, as in pygls
            pass
        finally:
            self.shutdown()

    async def _serve(self, reader: FrameReader) -> None:
        loop = asyncio.get_running_loop()
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="marionette-read") as reading:
            while self._stop_event is not None and not self._stop_event.is_set():
                frame = await loop.run_in_executor(reading, reader.next)
                for problem in frame.problems:
                    self.complain(f"bad frame from the client: {problem}")
                if frame.body is None:
                    break
                self.protocol.receive(frame.body)  # type: ignore[attr-defined]

    def complain(self, text: str) -> None:
        """Say it on stderr and in the client's log (`window/logMessage`)."""
        logger.warning("%s", text)
        self.window_log_message(types.LogMessageParams(types.MessageType.Warning, text))

    def lane(self, uri: str) -> Lane:
        if uri not in self.lanes:
            self.lanes[uri] = Lane(uri)
        return self.lanes[uri]

    def overlay(self) -> dict[Path, str]:
        """Every open buffer's text, by the path it has (or will have) on disk."""
        return {document_path(uri): doc.source for uri, doc in self.workspace.text_documents.items()}

    def edited(self, uri: str) -> None:
        """Check `uri` again, and every open document whose last check read it (it `use`s it)."""
        self.generation += 1
        path = document_path(uri)
        for other, last in self.parsed.items():
            if other != uri and path in last.reads:
                last.index = None  # its last version that parsed reads this file: check it again when asked
        for other in [uri, *(o for o, files in self.reads.items() if o != uri and path in files)]:
            if other in self.workspace.text_documents:
                self.refresh(other)

    def refresh(self, uri: str) -> None:
        old = self.pending.pop(uri, None)
        if old is not None:
            old.cancel()
        self.pending[uri] = asyncio.ensure_future(self._publish(uri))

    async def _publish(self, uri: str) -> None:
        doc = self.workspace.text_documents.get(uri)
        if doc is None:
            return
        version, text, path = doc.version, doc.source, document_path(uri)
        overlay, codec = self.overlay(), self.workspace.position_codec
        checked = await self.lane(uri).submit(lambda: check_document(path, text, overlay, codec,
                                                                     self.allow_outside_root, self.recordings))
        current = self.workspace.text_documents.get(uri)
        if current is None or current.version != version:
            return  # closed or edited meanwhile: a newer check is on its way
        self.reads[uri] = checked.reads
        self.indexes[uri] = checked.index
        if checked.parsed and checked.index is not None:  # hover and definition fall back on it later
            self.parsed[uri] = Parsed(text, checked.reads, checked.index)
        self.text_document_publish_diagnostics(types.PublishDiagnosticsParams(uri, checked.items, version))

    async def index(self, uri: str) -> Index | None:
        """The index of the document's latest check, once every check of it under way is done."""
        while (task := self.pending.get(uri)) is not None and not task.done():
            await asyncio.wait([task])  # not cancelled with this request; an edit may replace it meanwhile
        return self.indexes.get(uri)

    async def stale_index(self, uri: str) -> tuple[Index, str] | None:
        """The index of the document's last version that parsed (the other buffers as they are now)."""
        last = self.parsed.get(uri)
        if last is None:
            return None
        if last.index is None:  # a file it reads was edited since: check that text with the buffers of now
            generation, path = self.generation, document_path(uri)
            overlay = {**self.overlay(), path: last.text}
            made = await self.lane(uri).submit(lambda: check_old_text(path, overlay, self.allow_outside_root,
                                                                      self.recordings))
            if made is None:
                return None
            if self.generation == generation and self.parsed.get(uri) is last:  # nothing edited meanwhile
                last.reads, last.index = made
            return made[1], last.text
        return last.index, last.text

    async def answer(self, uri: str, position: types.Position,
                     respond: Callable[[Lookup, PositionCodec], T]) -> T | None:
        """`respond` to what is under the cursor, on the document's lane. While the buffer does not
        parse, the last version that did answers for the lines left as they were (`stale.LineMap`),
        its spans moved to where they are now."""
        index = await self.index(uri)
        if index is None:
            return None
        then = None if index.parsed else await self.stale_index(uri)
        doc = self.workspace.text_documents.get(uri)
        if doc is None:
            return None  # closed meanwhile
        source, codec = doc.source, self.workspace.position_codec
        return await self.lane(uri).submit(lambda: respond(look_up(index, then, source, position, codec), codec))


def look_up(index: Index, then: tuple[Index, str] | None, source: str, position: types.Position,
            codec: PositionCodec) -> Lookup:
    lines = lines_of(source)
    line, col = from_position(position, lines, codec)
    if then is None:
        return Lookup(index, index.at(line, col), lines, None)
    moves = LineMap(lines_of(then[1]), lines)
    old = moves.to_old(line)
    return Lookup(then[0], then[0].at(old, col) if old is not None else None, lines, moves)


@dataclass(frozen=True)
class Lookup:
    """The index that answers, the name under the cursor, the buffer's lines, and for an answer from
    the last version that parsed, how its lines moved since."""

    index: Index
    ref: Ref | None
    lines: list[str]
    moves: LineMap | None

    def here(self, span: Span) -> Span | None:
        """A span of the answering index's, in the current buffer if it lies in this document."""
        if self.moves is None or span.path != self.index.shown:
            return span
        return self.moves.moved(span)


def hover_of(found: Lookup, codec: PositionCodec) -> types.Hover | None:
    text = hover(found.index, found.ref) if found.ref is not None else None
    where = found.here(found.ref.span) if found.ref is not None else None
    if text is None or where is None:
        return None
    return types.Hover(types.MarkupContent(types.MarkupKind.Markdown, text), to_range(where, found.lines, codec))


def definition_of(found: Lookup, codec: PositionCodec) -> types.Location | None:
    span = found.index.definition(found.ref) if found.ref is not None else None
    if span is None:
        return None
    if span.path == found.index.shown:  # in this document: where it is in the buffer now
        span = found.here(span)
        if span is None:
            return None
        lines = found.lines
    else:
        lines = lines_of(found.index.text(span.path) or "")
    return types.Location(span_uri(span), to_range(span, lines, codec))


server = MarionetteServer()


@server.feature(types.TEXT_DOCUMENT_DID_OPEN)
def did_open(ls: MarionetteServer, params: types.DidOpenTextDocumentParams) -> None:
    ls.edited(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_CHANGE)
def did_change(ls: MarionetteServer, params: types.DidChangeTextDocumentParams) -> None:
    ls.edited(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_SAVE)
def did_save(ls: MarionetteServer, params: types.DidSaveTextDocumentParams) -> None:
    ls.edited(params.text_document.uri)


@server.feature(types.TEXT_DOCUMENT_DID_CLOSE)
def did_close(ls: MarionetteServer, params: types.DidCloseTextDocumentParams) -> None:
    """Clear its diagnostics; the documents that `use` it now read it from disk."""
    uri = params.text_document.uri
    pending = ls.pending.pop(uri, None)
    if pending is not None:
        pending.cancel()
    lane = ls.lanes.pop(uri, None)
    if lane is not None:
        lane.close()  # after what it has started; a job queued behind was cancelled with its check
    ls.indexes.pop(uri, None)
    ls.parsed.pop(uri, None)
    ls.edited(uri)
    ls.reads.pop(uri, None)
    ls.text_document_publish_diagnostics(types.PublishDiagnosticsParams(uri, []))


@server.feature(types.TEXT_DOCUMENT_HOVER)
async def on_hover(ls: MarionetteServer, params: types.HoverParams) -> types.Hover | None:
    return await ls.answer(params.text_document.uri, params.position, hover_of)


@server.feature(types.TEXT_DOCUMENT_DEFINITION)
async def on_definition(ls: MarionetteServer, params: types.DefinitionParams) -> types.Location | None:
    return await ls.answer(params.text_document.uri, params.position, definition_of)


@server.feature(types.TEXT_DOCUMENT_FORMATTING)
async def on_formatting(ls: MarionetteServer, params: types.DocumentFormattingParams) -> list[types.TextEdit] | None:
    """On the document's lane; only an open document (one never opened is not read from disk here)."""
    from marionette_lang.lsp.formatting import whole_document_edit

    uri = params.text_document.uri
    doc = ls.workspace.text_documents.get(uri)
    if doc is None:
        return None
    source, path, codec = doc.source, document_path(uri), ls.workspace.position_codec
    return await ls.lane(uri).submit(lambda: whole_document_edit(source, path, codec))


def serve(allow_outside_root: bool = False, recordings: Mapping[str, RecordingProcessor] | None = None) -> NoReturn:
    """Speak LSP on stdin and stdout, then end the process (exit status 0); anything else printed
    goes to stderr, not into the stream.

    `allow_outside_root` lets `use` leave the project root, as `check --allow-outside-root` does;
    `recordings` are the compiler's processors for recorded takes (the command layer's)."""
    server.allow_outside_root = allow_outside_root
    server.recordings = recordings or {}
    protocol_out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    sys.stdout = sys.stderr
    server.start_io(sys.stdin.buffer, protocol_out)
    # Leave without tearing the heap down: after a huge buffer, freeing its compilation object by
    # object takes seconds (5 s after a 1 MB one) while the client waits for the process to end.
    # Every response is written and flushed by now; stderr is flushed here.
    if not protocol_out.closed:  # `exit` closes it
        protocol_out.flush()
    sys.stderr.flush()
    os._exit(0)
