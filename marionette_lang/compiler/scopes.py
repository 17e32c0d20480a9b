"""Module scopes (issue 6): which declaration each name in each file means.

A *unit* is a file plus everything it brings in with plain `use`, transitively: one flat
namespace per kind, as every program had before issue 6. The compiled file heads the main unit;
each `use ... as NAME` heads another, reached from its includer as `NAME.decl`. A declaration gets
one table key however often its file is reached: its plain name when its file is in the main unit,
else `PREFIX.name` after the first alias path that reaches it. References are rewritten to those
keys in the trees, so the later stages keep looking names up in one flat table.
"""

from __future__ import annotations

import os
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from lark import Token, Tree

from marionette_lang.compiler.paths import STD_DIR, display, location, named
from marionette_lang.compiler.source import Alias, Loaded
from marionette_lang.compiler.syntax import span
from marionette_lang.compiler.table import KIND_OF, Decl, Table
from marionette_lang.core.diagnostics import Diagnostic, Diagnostics
from marionette_lang.core.names import did_you_mean

UNRESOLVED = "?"  # appended to a reference already reported here, so no table key matches it


@dataclass
class Unit:
    head: Path
    prefix: str  # "" for the compiled file's unit
    members: list[Path]  # load order
    names: dict[str, dict[str, Decl]] = field(default_factory=dict)  # kind -> plain name -> decl
    aliases: dict[str, Alias] = field(default_factory=dict)


def build_units(loaded: Loaded) -> list[Unit]:
    """The units, breadth first from the compiled file, so each prefix is the shortest alias path."""
    position = {p: i for i, p in enumerate(loaded.order)}
    units: dict[Path, Unit] = {}
    prefixes: set[str] = set()
    queue: deque[tuple[Path, str]] = deque([(loaded.entry, "")])
    while queue:
        head, prefix = queue.popleft()
        if head in units or head not in position:
            continue
        seen, todo = {head}, [head]
        while todo:
            for target in loaded.modules[todo.pop()].plain:
                if target not in seen and target in position:
                    seen.add(target)
                    todo.append(target)
        while prefix in prefixes:  # only after an alias clash (E134): keep keys apart anyway
            prefix += "#"
        prefixes.add(prefix)
        unit = units[head] = Unit(head, prefix, sorted(seen, key=position.__getitem__))
        for member in unit.members:
            queue.extend((a.target, f"{prefix}.{a.name}" if prefix else a.name)
                         for a in loaded.modules[member].aliases)
    return list(units.values())


class Scopes:
    """Declares every file's names in its units (E031/E133/E134), then resolves references (E135/E136)."""

    def __init__(self, loaded: Loaded, table: Table, diags: Diagnostics):
        self.loaded, self.table, self.diags = loaded, table, diags
        self.units = build_units(loaded)
        self.by_head = {u.head: u for u in self.units}
        self.home: dict[Path, Unit] = {}
        for unit in self.units:
            for member in unit.members:
                self.home.setdefault(member, unit)
        for path in loaded.order:  # every loaded file is reached through a `use`; this is only a guard
            self.home.setdefault(path, self.units[0])
        self.file_of = {display(p): p for p in loaded.order}

    # -- declarations ---------------------------------------------------------------------------
    def declare(self, decls: dict[Path, list[tuple[str, Decl]]]) -> None:
        """Fill each unit's namespaces and the table; `decls` holds (plain name, decl) per file."""
        for unit in self.units:
            for member in unit.members:
                for name, decl in decls.get(member, []):
                    kind = KIND_OF[decl.tree.data]
                    if kind == "scene" and unit.prefix:
                        continue  # a module's scenes are its own demos: not compiled from here
                    space = unit.names.setdefault(kind, {})
                    first = space.get(name)
                    if first is None:
                        space[name] = decl
                        if self.home[member] is unit:
                            getattr(self.table, kind)[decl.name] = decl
                    elif first is not decl:
                        self._clash(first, decl, kind, name)
            for member in unit.members:
                for alias in self.loaded.modules[member].aliases:
                    self._alias(unit, member, alias)

    def _clash(self, first: Decl, decl: Decl, kind: str, name: str) -> None:
        a, b = self.file_of[first.path], self.file_of[decl.path]
        if a == b:
            self.diags.error("E031", f"{decl.kind} `{decl.name}` is already defined as a {first.kind} "
                             f"at {location(first.span)}", decl.span,
                             "names of classes and species share one namespace" if kind == "body" else None)
            return
        route = self._route(b, a) or self._route(a, b)
        if route is not None:  # a file redefines what it brings in
            self._redefined(first, decl, name, route)
            return
        self.diags.error("E133", f"{decl.kind} `{decl.name}` is defined in two modules brought in unqualified\n"
                         f"defined at {location(first.span)} (include chain: {self.loaded.chain(a)})\n"
                         f"and at {location(decl.span)} (include chain: {self.loaded.chain(b)})", decl.span,
                         "bring one of them in qualified, `use \"FILE.mar\" as NAME`, and write "
                         f"`NAME.{name}` for its {decl.kind}")

    def _redefined(self, first: Decl, decl: Decl, name: str, route: list[Path]) -> None:
        """E031 across files: `route` is the plain `use`s from the file that brings the other in to it."""
        includer, hop, other = route[0], route[1], route[-1]
        chain = self.loaded.chain(includer, *(named(p) for p in route[1:]))
        use = f"use std.{hop.stem}" if hop.parent == STD_DIR else \
            f'use "{Path(os.path.relpath(hop, includer.parent)).as_posix()}"'
        mine = includer == self.file_of[decl.path]
        which = f"the {first.kind if mine else decl.kind} of {named(other)}"
        hint = (f"{'rename this ' + decl.kind if mine else 'rename one of them'}, or keep both: write "
                f"`{use} as NAME`{'' if mine else ' in ' + named(includer)} and `NAME.{name}` for {which}")
        if first.kind != decl.kind:
            hint += " (classes and species share one namespace)"
        self.diags.error("E031", f"{decl.kind} `{decl.name}` is already defined as a {first.kind} "
                         f"at {location(first.span)} (include chain: {chain})", decl.span, hint)

    def _route(self, start: Path, goal: Path) -> list[Path] | None:
        """The files from `start` to `goal` through plain `use`s, if it brings `goal` in (walked only when names
        clash), breadth first: the shortest way."""
        came: dict[Path, Path | None] = {start: None}
        todo = deque([start])
        while todo:
            current = todo.popleft()
            for target in self.loaded.modules[current].plain:
                if target in came or target not in self.loaded.modules:
                    continue
                came[target] = current
                if target == goal:
                    route: list[Path] = [goal]
                    while (back := came[route[-1]]) is not None:
                        route.append(back)
                    return route[::-1]
                todo.append(target)
        return None

    def _alias(self, unit: Unit, member: Path, alias: Alias) -> None:
        other = unit.aliases.get(alias.name)
        if other is not None:
            if other.target != alias.target:
                self.diags.error("E134", f"module alias `{alias.name}` names two modules: {named(other.target)} "
                                 f"at {location(other.span)}, and {named(alias.target)} here "
                                 f"(include chain: {self.loaded.chain(member)})", alias.span,
                                 "give one of them another alias")
            return
        taken = next((space[alias.name] for space in unit.names.values() if alias.name in space), None)
        if taken is not None:
            self.diags.error("E134", f"module alias `{alias.name}` clashes with {taken.kind} `{alias.name}` at "
                             f"{location(taken.span)} (include chain: {self.loaded.chain(member)})",
                             alias.span,
                             "pick an alias that no class, species, pose, script, tracker or scene is called")
        unit.aliases[alias.name] = alias

    # -- references -----------------------------------------------------------------------------
    def resolve(self) -> None:
        """Rewrite every reference to its declaration's table key, reporting the ones that name nothing."""
        for path in self.loaded.order:
            unit = self.home[path]
            parsed = self.loaded.modules[path].parsed
            for item in parsed.tree.children:
                if not isinstance(item, Tree) or (item.data == "scene_decl" and unit.prefix):
                    continue
                for holder, kind, word in _references(item):
                    tok = holder.children[0]
                    key = self._key(path, unit, tok, kind, word)
                    if key != str(tok):
                        holder.children[0] = Token.new_borrow_pos(tok.type, key, tok)

    def _key(self, path: Path, unit: Unit, tok: Token, kind: str, word: str) -> str:
        text, shown = str(tok), self.loaded.modules[path].parsed.path
        if "." not in text:
            decl = unit.names.get(kind, {}).get(text)
            if decl is not None:
                return decl.name
            if not unit.prefix or (kind == "pose" and text == "rest"):
                return text  # the later stages report it, as before issue 6
            return self._claim(tok, shown, "E030", f"unknown {word} `{text}` in module {named(unit.head)} "
                               f"(include chain: {self.loaded.chain(path)})", self._outside(text, kind, unit))
        alias_name, name = text.split(".", 1)
        alias = unit.aliases.get(alias_name)
        if alias is None:
            if any(alias_name in self.loaded.modules[m].lost_aliases for m in unit.members):
                return self._claim(tok, shown)  # its file failed to load: that error is the one to fix
            hint = did_you_mean(alias_name, unit.aliases, lambda a: f"{a}.{name}") or (
                f"module aliases here: {', '.join(sorted(unit.aliases))}" if unit.aliases
                else f"bring a module in with `use \"FILE.mar\" as {alias_name}`")
            return self._claim(tok, shown, "E135", f"unknown module alias `{alias_name}` in `{text}` "
                               f"(include chain: {self.loaded.chain(path)})", hint)
        target = self.by_head[alias.target]
        decl = target.names.get(kind, {}).get(name)
        if decl is not None:
            return decl.name
        known = target.names.get(kind, {})
        hint = did_you_mean(name, known, lambda n: f"{alias_name}.{n}") or (
            f"in `{alias_name}`: " + ", ".join(f"{alias_name}.{n}" for n in sorted(known)) if 0 < len(known) <= 8
            else None)
        return self._claim(tok, shown, "E136", f"module `{alias_name}` ({named(alias.target)}) has no {word} "
                           f"`{name}` (include chain: {self.loaded.chain(path, named(alias.target))})", hint)

    def _outside(self, name: str, kind: str, unit: Unit) -> str | None:
        """A hint for a name a module lacks: a close name in it, or where the name is declared elsewhere."""
        close = did_you_mean(name, unit.names.get(kind, {}))
        if close is not None:
            return close
        elsewhere = next((u.names[kind][name] for u in self.units if name in u.names.get(kind, {})), None)
        if elsewhere is None:
            return None
        file = self.file_of[elsewhere.path]
        if file.parent == STD_DIR:
            return f"`{name}` is in std.{file.stem}, which this module does not bring in: add `use std.{file.stem}`"
        return (f"`{name}` is declared at {location(elsewhere.span)}, which this module does not "
                "bring in: `use` that file here")

    def _claim(self, tok: Token, shown: str, code: str | None = None, message: str = "",
               hint: str | None = None) -> str:
        where = span(shown, tok)
        self.table.claimed.add(where)
        if code is not None:
            self.diags.error(code, message, where, hint)
            self.table.reported.add(Diagnostic("error", code, message, where, hint))
        return str(tok) + UNRESOLVED


def _references(item: Tree) -> list[tuple[Tree, str, str]]:
    """(node whose first child names something, namespace, what to call it) in a top-level item."""
    out: list[tuple[Tree, str, str]] = []
    decl = item.data
    for node in item.children:
        if not isinstance(node, Tree):
            continue
        if node.data == "base":
            out.append((node, "pose", "pose") if decl == "pose_decl" else (node, "body", "class"))
        elif node.data == "target":
            out.append((node, "body", "class"))
        elif node.data == "key":
            out.append((node, "pose", "pose"))
        elif node.data == "figure":
            for part in node.children:
                if not isinstance(part, Tree):
                    continue
                if part.data == "base":
                    out.append((part, "body", "class or species"))
                elif part.data == "play":
                    out.append((part, "script", "script"))
                elif part.data == "take":
                    out.extend((via, "tracker", "tracker") for via in part.children
                               if isinstance(via, Tree) and via.data == "via")
    return out
