"""Loading: read a file and everything it `use`s, in dependency order.

`use "path.mar"` resolves relative to the including file and must stay inside the project root
(compiler.project); `use std.NAME` resolves to the standard library shipped in the package.
`use ... as NAME` brings a file in under a module alias (compiler.scopes resolves the names).
Include cycles are reported with the whole chain; a file reached twice (a diamond) is loaded once.
"""

from __future__ import annotations

import codecs
import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path

from lark import Tree

from marionette_lang import LANGUAGE_VERSIONS
from marionette_lang.compiler.paths import STD_DIR, display, named
from marionette_lang.compiler.project import Project, escape, find_project
from marionette_lang.compiler.syntax import child, span, tokens
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.inputs import InputError, path_problem, read_bounded
from marionette_lang.core.names import did_you_mean
from marionette_lang.grammar import ParsedFile, parse

_UNSAVED: ContextVar[Mapping[Path, str] | None] = ContextVar("unsaved", default=None)  # see `unsaved`
MAX_FILE_BYTES = 16 * 1024 * 1024
# The hint of E130 to E132. The language server words the flag part its own way (lsp.checks).
OUTSIDE_ROOT_FLAG = "pass --allow-outside-root"
OUTSIDE_ROOT_HINT = ("keep used files inside the project (the folder of marionette.toml, else of the compiled file), "
                     f"or {OUTSIDE_ROOT_FLAG}")


def std_modules() -> list[str]:
    return sorted(p.stem for p in STD_DIR.glob("*.mar"))


@dataclass(frozen=True)
class Alias:
    """`use ... as NAME`: the alias, the file it names, and where it was said."""

    name: str
    target: Path
    span: Span


@dataclass
class Module:
    """A loaded file and its `use` edges; `parent` is the file that first reached it (the include chain)."""

    path: Path
    parsed: ParsedFile
    parent: Path | None
    plain: list[Path] = field(default_factory=list)
    aliases: list[Alias] = field(default_factory=list)
    lost_aliases: set[str] = field(default_factory=set)  # `use ... as NAME` whose file failed to load


@dataclass
class Loaded:
    entry: Path
    project: Project
    files: list[ParsedFile]  # dependencies before dependants
    modules: dict[Path, Module]
    order: list[Path] = field(default_factory=list)  # the paths of `files`

    def chain(self, path: Path | None, *then: str) -> str:
        """`main.mar -> lib/a.mar -> ...`: how the compiled file reaches `path`, then `then`.

        Library files are named as `use` names them, `main.mar -> std.human`."""
        links: list[str] = []
        while path is not None:
            links.append(named(path))
            module = self.modules.get(path)
            path = module.parent if module is not None else None
        return " -> ".join([*reversed(links), *then])


def load(path: Path, diags: Diagnostics, allow_outside_root: bool = False) -> Loaded:
    """Every file the program needs, dependencies before dependants.

    A depth-first walk over `use` lines with an explicit stack (the files being read, each
    with its `use` lines still to follow), so a long chain of files needs no deep recursion.
    """
    entry = _resolved(path) or Path(os.path.abspath(path))  # a link loop is reported when it is read
    loaded = Loaded(entry, find_project(entry, diags), [], {})
    done: set[Path] = set()
    stack: list[tuple[Path, ParsedFile, Iterator[Tree]]] = []
    _visit(entry, None, stack, None, diags, done, loaded)
    while stack:
        current, parsed, uses = stack[-1]
        use = next(uses, None)
        if use is None:
            stack.pop()
            done.add(current)
            loaded.files.append(parsed)
            loaded.order.append(current)
            continue
        root = STD_DIR if current.is_relative_to(STD_DIR) else loaded.project.root
        target, use_span = _resolve_use(use, current, parsed.path, diags, None if allow_outside_root else root,
                                        loaded)
        module = loaded.modules[current]
        alias = child(use, "alias")
        if target is None or not _visit(target, current, stack, use_span, diags, done, loaded):
            if alias is not None:
                module.lost_aliases.add(str(alias.children[0]))
            continue
        if alias is None:
            module.plain.append(target)
        else:
            module.aliases.append(Alias(str(alias.children[0]), target, use_span))
    return loaded


@contextmanager
def unsaved(texts: Mapping[Path, str]) -> Iterator[None]:
    """Inside, files at these paths read as these texts (an editor's unsaved buffers): compile one
    with `with unsaved({path: text}): compile_path(path, diags)`; `use` resolves as from the file."""
    token = _UNSAVED.set({Path(p).resolve(): t for p, t in texts.items()})
    try:
        yield
    finally:
        _UNSAVED.reset(token)


def _read(path: Path, diags: Diagnostics, at: Span | None) -> str | None:
    text = (_UNSAVED.get() or {}).get(path)
    if text is not None:
        return _unsaved(text)
    data = read_source(path, diags, at)
    return None if data is None else decode_source(path, data, diags)


def decode_source(path: Path, data: bytes, diags: Diagnostics) -> str | None:
    """A source file's bytes as text, as the lexer reads it; None after E001 when they are not UTF-8."""
    data = data.removeprefix(codecs.BOM_UTF8)  # a byte-order mark is allowed and dropped
    data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")  # universal newlines, as read_text has
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        _not_utf8(path, data, exc, diags)
        return None


def read_source(path: Path, diags: Diagnostics, at: Span | None) -> bytes | None:
    """A source file's bytes as stored, or None after E010: only a regular file (links followed) of
    at most MAX_FILE_BYTES is read (core.inputs), so a FIFO, a device or a huge file is refused."""
    try:
        return read_bounded(path, MAX_FILE_BYTES)
    except InputError as exc:
        if exc.too_large:
            diags.error("E010", f"`{display(path)}` is larger than {MAX_FILE_BYTES} bytes", at)
        else:
            diags.error("E010", f"cannot read `{_shown(path)}`: {exc.reason}", at)
    return None


def _shown(path: Path) -> str:
    """`display`, safe for a path the system would refuse (a NUL byte, too long)."""
    return display(path) if path_problem(path) is None else repr(str(path))[1:-1]


def _unsaved(text: str) -> str:
    """An editor's buffer read as `_read` reads a file: no byte-order mark, newlines only."""
    return text.removeprefix("\ufeff").replace("\r\n", "\n").replace("\r", "\n")


def _not_utf8(path: Path, data: bytes, exc: UnicodeDecodeError, diags: Diagnostics) -> None:
    """Locate the first byte that is not UTF-8 inside the file itself, with the line shown."""
    before = data[: exc.start]
    line = before.count(b"\n") + 1
    col = len(before[before.rfind(b"\n") + 1 :].decode("utf-8", errors="replace")) + 1
    shown = display(path)
    diags.sources[shown] = data.decode("utf-8", errors="replace")
    diags.error("E001", f"`{shown}` is not UTF-8 ({exc.reason})",
                Span(shown, line, col, line, col + 1), "save the file as UTF-8")


def _visit(path: Path, parent: Path | None, stack: list[tuple[Path, ParsedFile, Iterator[Tree]]],
           at: Span | None, diags: Diagnostics, done: set[Path], loaded: Loaded) -> bool:
    """Read and parse `path` and push it on `stack`, unless it is done, unreadable or closes a cycle.

    True when `path` is (or will be) a loaded module, so the `use` that reached it is an edge."""
    if path in done:
        return path in loaded.modules
    chain = [entry[0] for entry in stack]
    if path in chain:
        start = chain.index(path)
        loop = [*chain[start:], path]
        entered = f" (entered from {loaded.chain(chain[start - 1])})" if start > 0 else ""
        diags.error("E011", "include cycle: " + " -> ".join(display(p) for p in loop) + entered, at,
                    "remove one of the `use` lines in the cycle")
        return False
    text = _read(path, diags, at)
    if text is None:
        return False
    shown = display(path)
    diags.sources[shown] = text
    parsed = parse(text, shown, diags)
    if parsed is None:
        done.add(path)
        return False
    _check_version(parsed, diags)
    uses = [c for c in parsed.tree.children if isinstance(c, Tree) and c.data == "use"]  # top level only
    loaded.modules[path] = Module(path, parsed, parent)
    stack.append((path, parsed, iter(uses)))
    return True


def _resolve_use(use: Tree, path: Path, shown: str, diags: Diagnostics, root: Path | None,
                 loaded: Loaded) -> tuple[Path | None, Span]:
    """The file a `use` names; None after reporting it. `root` None: anywhere is allowed."""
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
    problem = path_problem(rel) or path_problem(path.parent / rel)
    if problem is not None:  # before the path reaches the system, which would raise
        diags.error("E010", f"cannot use `{repr(rel)[1:-1]}`: {problem}", where,
                    "paths in `use` are relative to the file that says them")
        return None, where
    target = _resolved(path.parent / rel)
    if target is None:
        diags.error("E010", f"cannot use `{rel}`: its symbolic links loop or cannot be followed", where,
                    "paths in `use` are relative to the file that says them")
        return None, where
    out = escape(rel, path, root) if root is not None else None
    if out is not None:
        diags.error(out.code, f"`use \"{rel}\"` {out.what} (include chain: "
                    f"{loaded.chain(path, display(target))})", where, OUTSIDE_ROOT_HINT)
        return None, where
    if not target.exists() and target not in (_UNSAVED.get() or {}):  # an unsaved buffer may be new
        siblings = [p.stem for p in target.parent.glob("*.mar")] if target.parent.is_dir() else []
        hint = did_you_mean(Path(rel).stem, siblings, lambda stem: stem + ".mar")  # ".mar" is no likeness
        diags.error("E010", f"cannot find `{rel}` (looked for `{display(target)}`)", where,
                    hint or "paths in `use` are relative to the file that says them")
        return None, where
    return target, where


def _resolved(path: Path) -> Path | None:
    """`path.resolve()`, or None where the system cannot follow its links (a loop raises)."""
    try:
        return path.resolve()
    except (OSError, RuntimeError):
        return None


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
