"""Exit codes of every command (SPEC section 7), defined once."""

from __future__ import annotations

from enum import IntEnum


class Exit(IntEnum):
    OK = 0  # success
    INPUT_ERROR = 1  # the input has errors (diagnostics say which)
    USAGE = 2  # wrong usage of the command line
    INTERNAL = 3  # a bug in marionette_lang
    INTERRUPTED = 130  # Ctrl-C, as a shell reports SIGINT
    TERMINATED = 143  # SIGTERM, as a shell reports it (cli.py: the same cleanup as Ctrl-C)
