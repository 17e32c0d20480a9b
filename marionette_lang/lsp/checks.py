"""Diagnostics as you type: compile a buffer (and the other open buffers it `use`s) and
turn every diagnostic into an LSP one; the compilation is kept for lsp.symbols."""

from __future__ import annotations

import sys
import traceback
from collections.abc import Mapping
from pathlib import Path

from lsprotocol import types
from pygls.workspace.position_codec import PositionCodec

from marionette_lang.compiler import Compilation, compile_file
from marionette_lang.compiler.source import OUTSIDE_ROOT_FLAG, OUTSIDE_ROOT_HINT, unsaved
from marionette_lang.core.diagnostics import Diagnostic, Diagnostics
from marionette_lang.core.ir import RecordingProcessor
from marionette_lang.lsp.positions import lines_of, span_file, span_uri, to_range

MAX_PUBLISHED = 1000  # diagnostics per document: a hostile buffer's 500,000 would stall client and server alike
SEVERITY = {"error": types.DiagnosticSeverity.Error, "warning": types.DiagnosticSeverity.Warning}
# E130 to E132 say how to let `use` out of the project root: here that is the server's own flag.
HINTS = {OUTSIDE_ROOT_HINT: OUTSIDE_ROOT_HINT.replace(
    OUTSIDE_ROOT_FLAG, "start the language server as `marionette lsp --allow-outside-root` (docs/editors.md)")}


def check(path: Path, overlay: Mapping[Path, str], allow_outside_root: bool = False,
          recordings: Mapping[str, RecordingProcessor] | None = None) -> tuple[Diagnostics, Compilation | None]:
    """Compile `path` as the compiler would, with the open buffers' texts in place of their files.

    The compilation comes back with the diagnostics so hover and go-to-definition (lsp.symbols) read
    its stages instead of running them again; None when the compiler failed (E000)."""
    diags = Diagnostics()
    try:
        with unsaved(overlay):
            return diags, compile_file(path, diags, allow_outside_root=allow_outside_root, recordings=recordings)
    except Exception as exc:  # a compiler bug must not take the server down
        traceback.print_exc(file=sys.stderr)
        diags.error("E000", f"internal error in the compiler ({type(exc).__name__}: {exc}); please report it")
    return diags, None


def to_lsp(diags: Diagnostics, path: Path, text: str, codec: PositionCodec) -> list[types.Diagnostic]:
    """Every diagnostic, for the document at `path` whose text is `text`.

    One located in another file (a `use`d one) sits at the document's start, saying where it is,
    with the real place as related information. Past `MAX_PUBLISHED`, one more counts the rest."""
    lines = lines_of(text)
    items = [_one(d, path, lines, diags, codec) for d in diags.items[:MAX_PUBLISHED]]
    if len(diags.items) > MAX_PUBLISHED:
        more = len(diags.items) - MAX_PUBLISHED
        items.append(types.Diagnostic(range=to_range(None, lines, codec), severity=types.DiagnosticSeverity.Warning,
                                      message=f"{more} more diagnostics not shown: `marionette check` lists them all",
                                      source="marionette"))
    return items


def _one(diag: Diagnostic, path: Path, lines: list[str], diags: Diagnostics, codec: PositionCodec) -> types.Diagnostic:
    message = diag.message
    related = None
    span = diag.span
    if span is not None and span_file(span).resolve() != path:
        message = f"{span.path}:{span.line}:{span.col}: {message}"
        where = to_range(span, lines_of(diags.sources.get(span.path, "")), codec)
        related = [types.DiagnosticRelatedInformation(types.Location(span_uri(span), where), diag.message)]
        span = None
    for other, note in diag.related:  # a layer hidden by another: the hider's place, with its note
        where = to_range(other, lines_of(diags.sources.get(other.path, "")), codec)
        related = [*(related or []), types.DiagnosticRelatedInformation(types.Location(span_uri(other), where), note)]
    if diag.hint:
        message += f"\nhint: {HINTS.get(diag.hint, diag.hint)}"
    return types.Diagnostic(range=to_range(span, lines, codec), message=message, severity=SEVERITY[diag.severity],
                            code=diag.code, source="marionette", related_information=related)
