"""Loading: read a file and everything it `use`s, in dependency order.

`use "path.mar"` resolves relative to the including file; `use std.NAME` resolves
to the standard library shipped in the package. Include cycles are reported with
the whole chain; a file reached twice (a diamond) is loaded once.
"""

from __future__ import annotations

import codecs
import os
from collections.abc import Iterator
from pathlib import Path

from lark import Tree

from marionette_lang import LANGUAGE_VERSIONS
from marionette_lang.compiler.diagnostics import Diagnostics, Span
from marionette_lang.compiler.names import did_you_mean
from marionette_lang.compiler.syntax import span, tokens
from marionette_lang.grammar import ParsedFile, parse

STD_DIR = Path(__file__).resolve().parent.parent / "std"
MAX_FILE_BYTES = 16 * 1024 * 1024


def display(path: Path) -> str:
    """A path as users typed it: relative to the working directory when inside it."""
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(path) if rel.startswith("..") else rel


def std_modules() -> list[str]:
    return sorted(p.stem for p in STD_DIR.glob("*.mar"))


def load(path: Path, diags: Diagnostics) -> list[ParsedFile]:
    """Every file the program needs, dependencies before dependants.

    A depth-first walk over `use` lines with an explicit stack (the files being read, each
    with its `use` lines still to follow), so a long chain of files needs no deep recursion.
    """
    order: list[ParsedFile] = []
    done: set[Path] = set()
    stack: list[tuple[Path, ParsedFile, Iterator[Tree]]] = []
    _visit(path.resolve(), stack, None, diags, done)
    while stack:
        current, parsed, uses = stack[-1]
        use = next(uses, None)
        if use is None:
            stack.pop()
            done.add(current)
            order.append(parsed)
            continue
        target, use_span = _resolve_use(use, current, parsed.path, diags)
        if target is not None:
            _visit(target, stack, use_span, diags, done)
    return order


def _read(path: Path, diags: Diagnostics, at: Span | None) -> str | None:
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            diags.error("E010", f"`{display(path)}` is larger than {MAX_FILE_BYTES} bytes", at)
            return None
        data = path.read_bytes().removeprefix(codecs.BOM_UTF8)  # a byte-order mark is allowed and dropped
        data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")  # universal newlines, as read_text has
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            _not_utf8(path, data, exc, diags)
            return None
    except OSError as exc:
        diags.error("E010", f"cannot read `{display(path)}`: {exc.strerror}", at)
    return None


def _not_utf8(path: Path, data: bytes, exc: UnicodeDecodeError, diags: Diagnostics) -> None:
    """Locate the first byte that is not UTF-8 inside the file itself, with the line shown."""
    before = data[: exc.start]
    line = before.count(b"\n") + 1
    col = len(before[before.rfind(b"\n") + 1 :].decode("utf-8", errors="replace")) + 1
    shown = display(path)
    diags.sources[shown] = data.decode("utf-8", errors="replace")
    diags.error("E001", f"`{shown}` is not UTF-8 ({exc.reason})",
                Span(shown, line, col, line, col + 1), "save the file as UTF-8")


def _visit(path: Path, stack: list[tuple[Path, ParsedFile, Iterator[Tree]]], at: Span | None,
           diags: Diagnostics, done: set[Path]) -> None:
    """Read and parse `path` and push it on `stack`, unless it is done, unreadable or closes a cycle."""
    if path in done:
        return
    chain = [entry[0] for entry in stack]
    if path in chain:
        loop = [*chain[chain.index(path):], path]
        diags.error("E011", "include cycle: " + " -> ".join(display(p) for p in loop), at,
                    "remove one of the `use` lines in the cycle")
        return
    text = _read(path, diags, at)
    if text is None:
        return
    shown = display(path)
    diags.sources[shown] = text
    parsed = parse(text, shown, diags)
    if parsed is None:
        done.add(path)
        return
    _check_version(parsed, diags)
    uses = [c for c in parsed.tree.children if isinstance(c, Tree) and c.data == "use"]  # top level only
    stack.append((path, parsed, iter(uses)))


def _resolve_use(use: Tree, path: Path, shown: str, diags: Diagnostics) -> tuple[Path | None, Span]:
    where = span(shown, use)
    arg = use.children[0]
    if isinstance(arg, Tree):  # module: std.NAME
        parts = [str(t) for t in tokens(arg)]
        if parts[0] != "std" or len(parts) != 2 or parts[1] not in std_modules():
            name = ".".join(parts)
            hint = did_you_mean(name, [f"std.{m}" for m in std_modules()])
            diags.error("E012", f"unknown library module `{name}`", where,
                        hint or "library modules: " + ", ".join(f"std.{m}" for m in std_modules()))
            return None, where
        return STD_DIR / f"{parts[1]}.mar", where
    rel = str(arg)[1:-1]
    target = (path.parent / rel).resolve()
    if not target.is_file():
        siblings = [p.stem for p in target.parent.glob("*.mar")] if target.parent.is_dir() else []
        hint = did_you_mean(Path(rel).stem, siblings, lambda stem: stem + ".mar")  # ".mar" is no likeness
        diags.error("E010", f"cannot find `{rel}` (looked for `{display(target)}`)", where,
                    hint or "paths in `use` are relative to the file that says them")
        return None, where
    return target, where


def _check_version(parsed: ParsedFile, diags: Diagnostics) -> None:
    for i, item in enumerate(parsed.tree.children):
        if isinstance(item, Tree) and item.data == "version":
            tok = item.children[0]
            where = span(parsed.path, item)
            if i != 0:
                diags.error("E002", "`marionette VERSION` must be the first statement", where)
            elif str(tok) not in {str(v) for v in LANGUAGE_VERSIONS}:
                diags.error("E002", f"unknown language version `{tok}`", span(parsed.path, tok),
                            "this compiler reads: " + ", ".join(f"marionette {v}" for v in LANGUAGE_VERSIONS))
