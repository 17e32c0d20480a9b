"""`marionette fmt FILE... [--check] [--diff]` (SPEC section 7, docs/fmt.md).

Plain `fmt` rewrites each file that changes, atomically; `--check` (for CI) and `--diff` write
nothing. A file that does not read or parse is reported as `check` reports it and left as it is.

Its arguments are declared in marionette_lang/cli.py (`_fmt_parser`): `marionette` builds every
command's parser on each run, and importing this module imports the formatter package, which
`marionette check` should not pay for.
"""

from __future__ import annotations

import argparse
import difflib
import os
import sys
from pathlib import Path

from marionette_lang.compiler.source import _read, display
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.outputs import write_text_atomic
from marionette_lang.format import FormatError, format_source

OK, INPUT_ERROR = 0, 1


def sources(paths: list[Path]) -> list[Path]:
    """The files named, with a folder standing for every `.mar` file under it (sorted)."""
    out: list[Path] = []
    for path in paths:
        out += sorted(p for p in path.rglob("*.mar") if p.is_file()) if path.is_dir() else [path]
    return out


def run(args: argparse.Namespace) -> int:
    status = OK
    for path in sources(args.files):
        shown = display(path.resolve())
        diags = Diagnostics()
        text = _read(path, diags, None)
        try:
            if text is None:
                raise FormatError(diags)
            formatted = format_source(text, shown)
        except FormatError as exc:
            exc.diagnostics.print()
            status = INPUT_ERROR
            continue
        raw = path.read_bytes()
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
            status = INPUT_ERROR
        elif not args.diff:
            _rewrite(path, formatted)
            print(f"formatted {shown}", file=sys.stderr)
    return status


def _rewrite(path: Path, text: str) -> None:
    """Replace the file's text atomically, keeping its mode (and a symlink, by writing its target)."""
    target = path.resolve()
    mode = target.stat().st_mode
    write_text_atomic(target, text)
    os.chmod(target, mode & 0o7777)
