"""Loading: read a file and everything it `use`s, in dependency order.

`use "path.mar"` resolves relative to the including file; `use std.NAME` resolves
to the standard library shipped in the package. Include cycles are reported with
the whole chain; a file reached twice (a diamond) is loaded once.
"""

from __future__ import annotations

import os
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
    """Every file the program needs, dependencies before dependants."""
    order: list[ParsedFile] = []
    done: set[Path] = set()
    _visit(path.resolve(), [], None, diags, order, done)
    return order


def _read(path: Path, diags: Diagnostics, at: Span | None) -> str | None:
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            diags.error("E010", f"`{display(path)}` is larger than {MAX_FILE_BYTES} bytes", at)
            return None
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        diags.error("E001", f"`{display(path)}` is not UTF-8 ({exc.reason} at byte {exc.start})", at)
    except OSError as exc:
        diags.error("E010", f"cannot read `{display(path)}`: {exc.strerror}", at)
    return None


def _visit(path: Path, chain: list[Path], at: Span | None, diags: Diagnostics,
           order: list[ParsedFile], done: set[Path]) -> None:
    if path in done:
        return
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
    for use in parsed.tree.find_data("use"):
        target, use_span = _resolve_use(use, path, shown, diags)
        if target is not None:
            _visit(target, [*chain, path], use_span, diags, order, done)
    done.add(path)
    order.append(parsed)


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
        siblings = [p.name for p in target.parent.glob("*.mar")] if target.parent.is_dir() else []
        hint = did_you_mean(Path(rel).name, siblings)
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
