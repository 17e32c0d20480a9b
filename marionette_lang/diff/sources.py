"""Where each side of a diff comes from: a file, `REV:path` from git, or git's external-diff temp file.

A version read from git is written into a temporary folder at its place in the repository,
with the files it names (`use "..."`, `take "..."`, `calibration "..."`) beside it, so
relative paths resolve as they did in that revision. For `REV:path` those files come from
the same revision; git's external-diff driver is given only the changed file, so its files
come from the working tree. Diagnostics name materialised files as `REV:path`, not by
their temporary paths.
"""

from __future__ import annotations

import posixpath
import subprocess
import tempfile
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from lark import Token

from marionette_lang.compiler.source import MAX_FILE_BYTES, display
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.inputs import InputError, read_bounded

NULL = "/dev/null"
PATH_ITEMS = ("use", "take", "calibration")  # the statements that name a file relative to their own
CONFIG = "marionette.toml"  # compiler.project: the nearest one above a file marks the project root


class SourceError(Exception):
    """A side that cannot be read; its message is one line."""


@dataclass
class Side:
    path: Path | None  # None: the file does not exist on this side (git's /dev/null)
    labels: dict[str, str] = field(default_factory=dict)  # a materialised file's display path -> its name
    root: Path | None = None  # the temporary folder, when materialised
    prefix: str = ""  # what the folder's path becomes in other paths under it (`HEAD:`)

    def text(self) -> str:
        return "" if self.path is None else _read(self.path).decode("utf-8", errors="replace")


def _read(path: Path) -> bytes:
    """A side's file, read as the compiler reads a source (a regular file within its size cap:
    git hands the driver a path, which may be anything); SourceError if it is not one."""
    try:
        return read_bounded(path, MAX_FILE_BYTES)
    except InputError as exc:
        raise SourceError(f"cannot read `{path}`: {exc}") from None


def git(args: list[str], cwd: Path | None = None) -> bytes:
    """Run git; its first line of complaint becomes a SourceError."""
    try:
        run = subprocess.run(["git", *args], cwd=cwd, capture_output=True, check=False)
    except FileNotFoundError:
        raise SourceError("cannot run git: it is not installed or not on PATH") from None
    if run.returncode != 0:
        lines = run.stderr.decode("utf-8", errors="replace").strip().splitlines()
        raise SourceError(lines[0] if lines else f"git {' '.join(args)} failed with status {run.returncode}")
    return run.stdout


def toplevel() -> Path:
    return Path(git(["rev-parse", "--show-toplevel"]).decode().strip())


def is_revision(arg: str) -> bool:
    """`REV:path` unless a file of that name exists (a path wins over a revision)."""
    return ":" in arg and not Path(arg).exists()


def from_argument(arg: str, stack: ExitStack) -> Side:
    if not is_revision(arg):
        return Side(Path(arg))
    rev, _, path = arg.partition(":")
    try:
        rel = path
        if path.startswith(("./", "../")) or path in (".", ".."):
            rel = git(["rev-parse", "--show-prefix"]).decode().strip() + path
        rel = posixpath.normpath(rel)
        kind = git(["cat-file", "-t", f"{rev}:{rel}"]).decode().strip()
        main = git(["show", f"{rev}:{rel}"]) if kind == "blob" else b""
    except SourceError as exc:
        raise SourceError(f"cannot read `{arg}` from git: {exc}") from None
    if kind != "blob":
        raise SourceError(f"cannot read `{arg}` from git: it is a {kind}, not a file")

    def fetch(dep: str) -> bytes | None:
        try:
            return git(["show", f"{rev}:{dep}"])
        except SourceError:
            return None  # missing in that revision: the compiler reports it, under its git name

    return materialise(rel, main, fetch, stack, f"{rev}:", lambda p: f"{rev}:{p}")


def from_git_driver(path: str, file: str, which: str, stack: ExitStack) -> Side:
    """One side of git's external-diff call: `file` is a temporary copy of `path`, the working
    tree's own file, or /dev/null."""
    if file == NULL:
        return Side(None)
    try:
        top = toplevel()
    except SourceError:
        top = Path.cwd()
    if Path(file).resolve() == (top / path).resolve():
        return Side(Path(file))

    def fetch(dep: str) -> bytes | None:
        source = top / dep
        return _read(source) if source.is_file() else None

    return materialise(path, _read(Path(file)), fetch, stack, "",
                       lambda p: f"{which}/{p}" if p == path else f"{p} (working tree)")


def materialise(rel: str, main: bytes, fetch: Callable[[str], bytes | None], stack: ExitStack, prefix: str,
                label: Callable[[str], str]) -> Side:
    """Write `main` at `rel` in a temporary folder, and the files it names (transitively through
    `use`) and the project's marionette.toml wherever `fetch` finds them; names outside the
    repository are left to fail."""
    root = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="marionette-diff-"))).resolve()
    side = Side(root / rel, {}, root, prefix)
    pending = [(rel, main)]
    folder = posixpath.dirname(rel)
    while True:  # the project's marionette.toml decides its root, and so what `use` may reach
        config = fetch(posixpath.join(folder, CONFIG))
        if config is not None:
            pending.append((posixpath.join(folder, CONFIG), config))
            break
        if not folder:
            break
        folder = posixpath.dirname(folder)
    written = {name for name, _ in pending}
    while pending:
        name, data = pending.pop()
        target = root / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        written.add(name)
        side.labels[display(target)] = label(name)
        if not name.endswith(".mar"):
            continue
        for named in referenced(data):
            dep = posixpath.normpath(posixpath.join(posixpath.dirname(name), named))
            if posixpath.isabs(named) or dep.startswith("..") or dep in written:
                continue
            found = fetch(dep)
            if found is not None:
                pending.append((dep, found))
                written.add(dep)
    return side


def referenced(data: bytes) -> list[str]:
    """The paths a source names; nothing when it does not parse (the compiler will say why)."""
    from marionette_lang.grammar import parse

    parsed = parse(data.decode("utf-8", errors="replace"), "-", Diagnostics())
    if parsed is None:
        return []
    return [str(tok)[1:-1] for item in parsed.tree.iter_subtrees()
            if item.data in PATH_ITEMS for tok in item.children if isinstance(tok, Token) and tok.type == "STRING"]


def relabel(diags: Diagnostics, sides: list[Side]) -> Diagnostics:
    """The diagnostics with materialised files named as git names them, not by temporary paths."""
    from dataclasses import replace

    labels = sorted(((k, v) for side in sides for k, v in side.labels.items()), key=lambda kv: -len(kv[0]))
    labels += [(display(side.root) + "/", side.prefix) for side in sides if side.root is not None]

    def name(text: str) -> str:
        for shown, label in labels:
            text = text.replace(shown, label)
        return text

    out = Diagnostics(sources={name(k): v for k, v in diags.sources.items()})
    for d in diags.items:
        span = replace(d.span, path=name(d.span.path)) if d.span is not None else None
        related = tuple((replace(where, path=name(where.path)), note) for where, note in d.related)
        out.add(replace(d, message=name(d.message), span=span, hint=name(d.hint) if d.hint else None,
                        related=related))
    return out
