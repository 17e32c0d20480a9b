"""What the name under the cursor means and where it is defined.

An `Index` reads the compilation lsp.checks made of a document and the files it brings in
(the loaded files, the symbol table, bodies and poses), so a lookup runs no stage again;
lookups classify the token under the cursor by the syntax around it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lark import Token, Tree

from marionette_lang.compiler import Compilation
from marionette_lang.compiler.declarations import KIND_OF, Decl
from marionette_lang.compiler.poses import REST
from marionette_lang.compiler.source import STD_DIR, display
from marionette_lang.compiler.syntax import child, span, tokens
from marionette_lang.core.diagnostics import Span
from marionette_lang.core.ir import Body, Segment
from marionette_lang.grammar import ParsedFile

NAMED = ("NAME", "QNAME", "STRING", "ADD")  # the tokens a lookup may land on
SOURCES = ("play", "take", "walk")  # a figure's motion sources: layers (issue 16)
# The node a reference sits in -> the kind of thing it names (a `base` depends on the node around it).
REFERENCES = {"target": "body", "play": "script", "via": "tracker"}
USES = ("use", "module", "alias")  # a `use` line's path, module name or alias: the file it brings in


@dataclass(frozen=True)
class Ref:
    """A name in the source: `kind` is body, pose, script, scene, tracker, segment or file."""

    kind: str
    name: str
    span: Span
    owner: str | None = None  # a segment's class or species; a layer's figure's body
    file: Path | None = None  # the file a `use` brings in
    source: Tree | None = None  # the `play`, `take` or `walk` a script name, take file or `add` is part of


class Index:
    """A document and every file it `use`s, as its compilation read them (errors ignored)."""

    def __init__(self, path: Path, compiled: Compilation):
        self.path = path.resolve()
        self.shown = display(self.path)
        self.files: dict[str, ParsedFile] = {f.path: f for f in compiled.loaded.files}
        # References are rewritten in the trees to table keys (`lib.female_50` for a module brought
        # in `as lib`), so a name under the cursor is looked up in the table as it is.
        self.table = compiled.table
        # Resolved by the compile already; what one resolved anew here reports goes to the compile's
        # bag, published before, so a lookup adds no diagnostic.
        self.bodies, self.poses = compiled.bodies, compiled.poses

    @property
    def parsed(self) -> bool:
        """Whether the document itself parsed (with a syntax error it has no tree)."""
        return self.shown in self.files

    def text(self, shown: str) -> str | None:
        parsed = self.files.get(shown)
        return parsed.text if parsed else None

    def decl(self, kind: str, name: str) -> Decl | None:
        space: dict[str, Decl] | None = getattr(self.table, kind, None) if kind != "file" else None
        return space.get(name) if space is not None else None

    def body(self, name: str | None) -> Body | None:
        return self.bodies.get(name) if name is not None and name in self.table.body else None

    def segment(self, ref: Ref) -> Segment | None:
        body = self.body(ref.owner)
        return body.segments[body.index(ref.name)] if body is not None and ref.name in body.names else None

    def pose_target(self, name: str) -> str | None:
        decl = self.poses.decl(name) if name in self.table.pose else None
        return decl.target if decl is not None else None

    def at(self, line: int, col: int) -> Ref | None:
        """The name at a 1-based line and column of the document, if it names something."""
        parsed = self.files.get(self.shown)
        found = _find(parsed.tree, line, col, []) if parsed is not None else None
        return self._classify(*found) if found is not None else None

    def definition(self, ref: Ref) -> Span | None:
        if ref.kind == "file":
            return Span(display(ref.file), 1, 1, 1, 1) if ref.file is not None and ref.file.is_file() else None
        if ref.kind == "segment":
            seg = self.segment(ref)
            return seg.span if seg is not None else None
        decl = self.decl(ref.kind, ref.name)
        return decl.span if decl is not None else None

    def _classify(self, tok: Token, chain: list[Tree]) -> Ref | None:
        parent, top = chain[-1], chain[1] if len(chain) > 1 else chain[-1]
        where = span(self.shown, tok)
        name, data = str(tok), parent.data
        names = tokens(parent)
        first = names[0] is tok
        if data in KIND_OF and first:
            return Ref(KIND_OF[data], name, where)
        if data == "base":
            return Ref("pose" if chain[-2].data == "pose_decl" else "body", name, where)
        if data in USES:
            use = parent if data == "use" else chain[-2]
            return Ref("file", name, where, file=_use_target(use, self.path))
        if data in SOURCES or (data == "layer_add" and chain[-2].data in SOURCES):
            source = parent if data in SOURCES else chain[-2]
            kind = "script" if data == "play" else "layer"
            named = tokens(source)  # on `add`, the layer is its source's: the script's name or the take's file
            return Ref(kind, str(named[0]) if named else name, where, owner=_figure_body(chain), source=source)
        if data in REFERENCES:
            return Ref(REFERENCES[data], name, where)
        if data == "key" and first:
            return Ref("pose", name, where)
        segment = (data in ("segment", "parent", "track") or (data == "pose_item" and first)
                   or (data == "led" and names[-1] is tok) or (data == "derive" and names[1] is not tok))
        owner = self._owner(top) if segment else None
        return Ref("segment", name, where, owner) if owner is not None else None

    def _owner(self, top: Tree) -> str | None:
        """The class or species whose segments a declaration's lines name."""
        if top.data in ("class_decl", "species_decl"):
            return str(tokens(top)[0])
        if top.data == "pose_decl":
            return self.pose_target(str(tokens(top)[0]))
        target = child(top, "target")
        return str(tokens(target)[0]) if target is not None else None


def _figure_body(chain: list[Tree]) -> str | None:
    """The class or species of the figure a source is written in."""
    figure = next((t for t in reversed(chain) if t.data == "figure"), None)
    base = child(figure, "base") if figure is not None else None
    return str(tokens(base)[0]) if base is not None else None


def _find(tree: Tree, line: int, col: int, chain: list[Tree]) -> tuple[Token, list[Tree]] | None:
    """The name or string token at (line, col), the cursor touching either end, and the nodes around it."""
    for c in tree.children:
        if isinstance(c, Token):
            if c.type in NAMED and c.line == line and (c.column or 0) <= col <= (c.end_column or 0):
                return c, [*chain, tree]
            continue
        meta = c.meta
        if not meta.empty and (meta.line, meta.column) <= (line, col) <= (meta.end_line, meta.end_column):
            found = _find(c, line, col, [*chain, tree])
            if found is not None:
                return found
    return None


def _use_target(use: Tree, path: Path) -> Path:
    """The file a `use` in the file at `path` names (`use "rel.mar"` or `use std.NAME`)."""
    arg = use.children[0]
    if isinstance(arg, Tree):
        return STD_DIR / f"{tokens(arg)[-1]}.mar"
    return (path.parent / str(arg)[1:-1]).resolve()


def is_rest(ref: Ref) -> bool:
    return ref.kind == "pose" and ref.name == REST
