"""The pygls server: document sync, diagnostics, formatting, hover and go-to-definition."""

from __future__ import annotations

import asyncio
import os
import sys
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from lsprotocol import types
from pygls.lsp.server import LanguageServer

from marionette_lang import __version__
from marionette_lang.compiler import Compilation
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import RecordingProcessor
from marionette_lang.lsp.checks import check, to_lsp
from marionette_lang.lsp.hover import hover
from marionette_lang.lsp.positions import document_path, from_position, lines_of, shown_file, span_uri, to_range
from marionette_lang.lsp.stale import LineMap
from marionette_lang.lsp.symbols import Index, Ref


@dataclass
class Parsed:
    """A document's last version that parsed: its text, the files its check read, and the index of
    that check; None once one of those other files was edited (made again when asked for)."""

    text: str
    reads: set[Path]
    index: Index | None


class MarionetteServer(LanguageServer):
    """Compiles run one at a time off the event loop; a result older than its buffer is dropped.

    Hover and go-to-definition answer from the compilation of the document's latest check (an
    `Index` over it), waiting for a check still running: a lookup compiles nothing itself."""

    def __init__(self) -> None:
        super().__init__("marionette", __version__)
        self.compiler = ThreadPoolExecutor(max_workers=1, thread_name_prefix="marionette-check")
        self.pending: dict[str, asyncio.Future[None]] = {}
        self.generation = 0  # bumped by every edit
        self.indexes: dict[str, Index | None] = {}  # per document, its latest check's (None: the compiler failed)
        self.parsed: dict[str, Parsed] = {}  # per document, its last version that parsed
        self.reads: dict[str, set[Path]] = {}  # per document, the files its last check read
        self.allow_outside_root = False  # `marionette lsp --allow-outside-root`
        self.recordings: Mapping[str, RecordingProcessor] = {}  # the compiler's processors for recorded takes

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

    def check(self, path: Path, overlay: dict[Path, str]) -> asyncio.Future[tuple[Diagnostics, Compilation | None]]:
        return asyncio.get_running_loop().run_in_executor(self.compiler, check, path, overlay,
                                                          self.allow_outside_root, self.recordings)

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
        diags, compiled = await self.check(path, self.overlay())
        current = self.workspace.text_documents.get(uri)
        if current is None or current.version != version:
            return  # closed or edited meanwhile: a newer check is on its way
        self.reads[uri] = {shown_file(shown).resolve() for shown in diags.sources}
        index = self.indexes[uri] = Index(path, compiled) if compiled is not None else None
        if index is not None and not any(d.code == "E001" and d.span is not None
                                         and shown_file(d.span.path).resolve() == path for d in diags.items):
            # this version parsed: hover and definition fall back on it later
            self.parsed[uri] = Parsed(text, self.reads[uri], index)
        items = to_lsp(diags, path, text, self.workspace.position_codec)
        self.text_document_publish_diagnostics(types.PublishDiagnosticsParams(uri, items, version))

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
            generation = self.generation
            diags, compiled = await self.check(document_path(uri), {**self.overlay(), document_path(uri): last.text})
            if compiled is None:
                return None
            index = Index(document_path(uri), compiled)
            if self.generation == generation and self.parsed.get(uri) is last:  # nothing edited meanwhile
                last.reads, last.index = {shown_file(shown).resolve() for shown in diags.sources}, index
            return index, last.text
        return last.index, last.text

    async def lookup(self, uri: str, position: types.Position) -> Lookup | None:
        """What is under the cursor. While the buffer does not parse, the last version that did answers
        for the lines left as they were (`stale.LineMap`), its spans moved to where they are now."""
        index = await self.index(uri)
        if index is None:
            return None
        then = None if index.parsed else await self.stale_index(uri)
        if uri not in self.workspace.text_documents:
            return None  # closed meanwhile
        lines = lines_of(self.workspace.get_text_document(uri).source)
        line, col = from_position(position, lines, self.workspace.position_codec)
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
    ls.indexes.pop(uri, None)
    ls.parsed.pop(uri, None)
    ls.edited(uri)
    ls.reads.pop(uri, None)
    ls.text_document_publish_diagnostics(types.PublishDiagnosticsParams(uri, []))


@server.feature(types.TEXT_DOCUMENT_HOVER)
async def on_hover(ls: MarionetteServer, params: types.HoverParams) -> types.Hover | None:
    found = await ls.lookup(params.text_document.uri, params.position)
    if found is None:
        return None
    text = hover(found.index, found.ref) if found.ref is not None else None
    where = found.here(found.ref.span) if found.ref is not None else None
    if text is None or where is None:
        return None
    return types.Hover(types.MarkupContent(types.MarkupKind.Markdown, text),
                       to_range(where, found.lines, ls.workspace.position_codec))


@server.feature(types.TEXT_DOCUMENT_DEFINITION)
async def on_definition(ls: MarionetteServer, params: types.DefinitionParams) -> types.Location | None:
    found = await ls.lookup(params.text_document.uri, params.position)
    if found is None:
        return None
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
    return types.Location(span_uri(span), to_range(span, lines, ls.workspace.position_codec))


@server.feature(types.TEXT_DOCUMENT_FORMATTING)
def on_formatting(ls: MarionetteServer, params: types.DocumentFormattingParams) -> list[types.TextEdit] | None:
    from marionette_lang.lsp.formatting import whole_document_edit

    uri = params.text_document.uri
    return whole_document_edit(ls.workspace.get_text_document(uri).source, document_path(uri),
                               ls.workspace.position_codec)


def serve(allow_outside_root: bool = False, recordings: Mapping[str, RecordingProcessor] | None = None) -> int:
    """Speak LSP on stdin and stdout; anything else printed goes to stderr, not into the stream.

    `allow_outside_root` lets `use` leave the project root, as `check --allow-outside-root` does;
    `recordings` are the compiler's processors for recorded takes (the command layer's)."""
    server.allow_outside_root = allow_outside_root
    server.recordings = recordings or {}
    protocol_out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    sys.stdout = sys.stderr
    server.start_io(sys.stdin.buffer, protocol_out)
    server.compiler.shutdown(cancel_futures=True)
    return 0
