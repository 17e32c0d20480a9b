"""Where things are, both ways: URIs and paths, the compiler's spans and LSP ranges.

The compiler counts 1-based lines split at "\\n" and 1-based columns in code points; LSP
counts from 0, in the code units the client negotiated (UTF-16 unless it asked otherwise).
"""

from __future__ import annotations

import os
from pathlib import Path

from lsprotocol import types
from pygls.uris import from_fs_path, to_fs_path, urlparse
from pygls.workspace.position_codec import PositionCodec

from marionette_lang.core.diagnostics import Span


def document_path(uri: str) -> Path:
    """The file a document is (or will be) saved as; an unsaved `untitled:` one sits in the working directory."""
    fs = to_fs_path(uri)
    if fs is not None and urlparse(uri)[0] == "file":
        return Path(fs).resolve()
    name = Path(urlparse(uri)[2]).name or "untitled"
    return (Path.cwd() / name).with_suffix(".mar")


def shown_file(shown: str) -> Path:
    """The file the compiler names `shown` (as `display` shows it: relative to the working directory)."""
    return Path(os.path.abspath(shown))


def span_file(span: Span) -> Path:
    return shown_file(span.path)


def span_uri(span: Span) -> str:
    return from_fs_path(str(span_file(span))) or span.path


def lines_of(text: str) -> list[str]:
    """Lines as both the lexer and LSP count them (the text's newlines already made "\\n")."""
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def to_range(span: Span | None, lines: list[str], codec: PositionCodec) -> types.Range:
    """A compiler span as an LSP range in `codec`'s units; no span is the document's start."""
    if span is None:
        return types.Range(types.Position(0, 0), types.Position(0, 0))
    start = codec.position_to_client_units(lines, types.Position(span.line - 1, span.col - 1))
    end = codec.position_to_client_units(lines, types.Position(span.end_line - 1, span.end_col - 1))
    return types.Range(start, end)


def from_position(position: types.Position, lines: list[str], codec: PositionCodec) -> tuple[int, int]:
    """An LSP position as the compiler's 1-based line and column."""
    server = codec.position_from_client_units(lines, types.Position(position.line, position.character))
    return server.line + 1, server.character + 1
