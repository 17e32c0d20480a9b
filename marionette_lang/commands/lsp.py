"""`marionette lsp [--allow-outside-root]`: a language server on stdin and stdout, for editors
(docs/editors.md). The server is lsp/'s; this module gives it the processors for recorded takes."""

from __future__ import annotations

import argparse

from marionette_lang.commands.options import allow_outside_root

NAME = "lsp"
HELP = "a language server on stdin and stdout, for editors (docs/editors.md)"


def arguments(parser: argparse.ArgumentParser) -> None:
    allow_outside_root(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.lsp import serve
    from marionette_lang.tracking import RECORDINGS

    return serve(args.allow_outside_root, RECORDINGS)
