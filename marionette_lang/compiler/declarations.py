"""The symbol table: every top-level declaration of the loaded files, by kind and key.

Classes and species share one namespace (a figure names either); poses, scripts, scenes and
trackers have their own. Names are scoped by module (compiler.scopes): what a file brings in with
plain `use` shares its namespace; what it brings in `as NAME` is keyed `NAME.decl`. A second
declaration of a name is an error pointing at both.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from lark import Token, Tree

from marionette_lang.compiler.repeats import check_repeats
from marionette_lang.compiler.source import Loaded
from marionette_lang.compiler.syntax import first_token, head_span
from marionette_lang.core.diagnostics import Diagnostic, Diagnostics, Span

KIND_OF = {"class_decl": "body", "species_decl": "body", "pose_decl": "pose",
           "script_decl": "script", "scene_decl": "scene", "tracker_decl": "tracker"}


@dataclass(frozen=True)
class Decl:
    name: str  # the table key: the plain name, or `PREFIX.name` in a module brought in `as PREFIX`
    tree: Tree
    path: str
    span: Span

    @property
    def kind(self) -> str:
        return self.tree.data.removesuffix("_decl")


@dataclass
class Table:
    body: dict[str, Decl] = field(default_factory=dict)
    pose: dict[str, Decl] = field(default_factory=dict)
    script: dict[str, Decl] = field(default_factory=dict)
    scene: dict[str, Decl] = field(default_factory=dict)
    tracker: dict[str, Decl] = field(default_factory=dict)
    scene_order: dict[str, list[str]] = field(default_factory=dict)  # per file, for --scene defaults
    claimed: set[Span] = field(default_factory=set)  # references compiler.scopes already reported
    reported: set[Diagnostic] = field(default_factory=set)  # what it reported there

    @property
    def classes(self) -> list[str]:
        return [n for n, d in self.body.items() if d.kind == "class"]

    def drop_repeats(self, diags: Diagnostics) -> None:
        """Drop the later stages' "unknown" errors at references compiler.scopes reported itself."""
        if self.claimed:
            diags.items[:] = [d for d in diags.items if d in self.reported
                              or not (d.code == "E030" and d.span in self.claimed)]


def collect(loaded: Loaded, diags: Diagnostics) -> Table:
    from marionette_lang.compiler.scopes import Scopes

    table = Table()
    scopes = Scopes(loaded, table, diags)
    decls: dict[Path, list[tuple[str, Decl]]] = {}
    for path, parsed in zip(loaded.order, loaded.files, strict=True):
        check_repeats(parsed, diags)
        prefix = scopes.home[path].prefix
        own = decls[path] = []
        for item in parsed.tree.children:
            if not isinstance(item, Tree) or item.data not in KIND_OF:
                continue
            tok = first_token(item)
            assert tok is not None
            name = str(tok)
            if name == "rest" and item.data == "pose_decl":
                diags.error("E031", "`rest` is the built-in rest pose and cannot be redefined",
                            head_span(parsed.path, item))
                continue
            if prefix and item.data != "scene_decl":  # the key is the name later stages see, so rename the tree
                item.children[item.children.index(tok)] = tok = Token.new_borrow_pos(tok.type, f"{prefix}.{name}", tok)
            own.append((name, Decl(str(tok), item, parsed.path, head_span(parsed.path, item))))
    scopes.declare(decls)
    for parsed, own in zip(loaded.files, decls.values(), strict=True):
        table.scene_order[parsed.path] = [d.name for _, d in own if table.scene.get(d.name) is d]
    scopes.resolve()
    return table

