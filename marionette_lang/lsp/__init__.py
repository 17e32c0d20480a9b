"""`marionette lsp`: a language server over stdio (pygls).

Diagnostics as you type, formatting, hover and go-to-definition for `.mar` files;
docs/editors.md shows how to hook it into an editor.
"""

from __future__ import annotations

from collections.abc import Mapping

from marionette_lang.core.ir import RecordingProcessor


def serve(allow_outside_root: bool = False, recordings: Mapping[str, RecordingProcessor] | None = None) -> int:
    """Serve one client on stdin and stdout until it exits; `allow_outside_root` is
    `marionette lsp --allow-outside-root` (`use` may leave the project root, as for `check`);
    `recordings` maps a recording's suffix to its processor for `take ... via TRACKER`, as the
    compiler takes them: the command layer passes tracking's, so the server never imports it."""
    from marionette_lang.lsp.server import serve as run

    return run(allow_outside_root, recordings)
