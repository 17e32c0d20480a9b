"""`marionette fmt FILE... [--check] [--diff]` (SPEC section 7, docs/fmt.md).

Plain `fmt` rewrites each file that changes, atomically; `--check` (for CI) and `--diff` write
nothing. A file that does not read or parse is reported as `check` reports it and left as it is;
one that cannot be written (a read-only folder) is reported as E061, and the others still run.
The formatter (format/) is imported by `run`: `marionette check` does not pay for it.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from marionette_lang.core.exits import Exit

NAME = "fmt"
HELP = "canonical formatting, comments kept"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="a .mar file, or a folder of them")
    parser.add_argument("--check", action="store_true",
                        help="write nothing; name each file that would change and exit 1 if any would")
    parser.add_argument("--diff", action="store_true", help="write nothing; print a unified diff of the changes")


def run(args: argparse.Namespace) -> int:
    import difflib

    from marionette_lang.compiler.source import decode_source, display, read_source
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.format import FormatError, format_source
    from marionette_lang.format.files import rewrite, sources

    status = Exit.OK
    for path in sources(args.files):
        diags = Diagnostics()
        raw = read_source(path, diags, None)
        text = None if raw is None else decode_source(path, raw, diags)
        try:
            if raw is None or text is None:
                raise FormatError(diags)
            shown = display(path.resolve())
            formatted = format_source(text, shown)
        except FormatError as exc:
            exc.diagnostics.print()
            status = Exit.INPUT_ERROR
            continue
        if formatted.encode("utf-8") == raw:
            continue
        if args.diff:
            old, new = (shown, shown) if os.path.isabs(shown) else (f"a/{shown}", f"b/{shown}")  # patch -p0 / -p1
            diff = difflib.unified_diff(raw.decode("utf-8").splitlines(keepends=True),
                                        formatted.splitlines(keepends=True), old, new)
            sys.stdout.writelines(ln if ln.endswith("\n") else ln + "\n\\ No newline at end of file\n" for ln in diff)
        if args.check:
            if not args.diff:  # the diff names the file already, and stays a patch
                print(shown)
            status = Exit.INPUT_ERROR
        elif not args.diff:
            try:
                rewrite(path, formatted)
            except OSError as exc:
                diags.error("E061", f"cannot write `{shown}`: {exc.strerror or exc}", None,
                            "make the file and its folder writable, or run `marionette fmt --check`")
                diags.print()
                status = Exit.INPUT_ERROR
                continue
            print(f"formatted {shown}", file=sys.stderr)
    return status
