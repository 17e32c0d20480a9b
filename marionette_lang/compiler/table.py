"""The symbol table's types: a declaration, and the table of them by kind and key.

They live apart from compiler.declarations, which fills the table, because compiler.scopes fills it
too and declarations runs scopes: both import them from here, and scopes never imports declarations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lark import Tree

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
            diags.keep(lambda d: d in self.reported or not (d.code == "E030" and d.span in self.claimed))
