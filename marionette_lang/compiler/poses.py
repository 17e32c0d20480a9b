"""Poses: partial joint angles for a class, resolved per body and checked against limits.

A pose names only what changes; everything else keeps the rest angle (or, for an
extending pose, its base's value). `rest` is built in. Limits and locks are checked
where a pose meets a body; with `clamp` a violation is clamped and becomes a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from marionette_lang.compiler import units
from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import Decl, Table
from marionette_lang.compiler.diagnostics import Diagnostics, Span
from marionette_lang.compiler.ir import AXES, Body, PoseValues
from marionette_lang.compiler.names import did_you_mean
from marionette_lang.compiler.syntax import span, subtrees, tokens

REST = "rest"


@dataclass(frozen=True)
class Entry:
    segment: str
    span: Span
    angles: tuple[tuple[int, float, Span], ...]
    at: tuple[tuple[float, float, float], Span] | None


@dataclass(frozen=True)
class PoseDecl:
    name: str
    target: str | None  # the class it is for, after inheriting from its base
    chain: tuple[tuple[Entry, ...], ...]  # base first
    span: Span


def deg(value: float) -> str:
    return f"{math.degrees(value):.6g}deg"


class Poses:
    def __init__(self, table: Table, bodies: Bodies, diags: Diagnostics, clamp: bool):
        self.table, self.bodies, self.diags, self.clamp = table, bodies, diags, clamp
        self._decls: dict[str, PoseDecl | None] = {}
        self._active: list[str] = []
        self._values: dict[tuple[str, str], PoseValues | None] = {}

    def decl(self, name: str) -> PoseDecl | None:
        if name not in self._decls:
            self._decls[name] = self._read(self.table.pose[name])
        return self._decls[name]

    def known(self) -> list[str]:
        return [REST, *self.table.pose]

    def _read(self, decl: Decl) -> PoseDecl | None:
        if decl.name in self._active:
            loop = [*self._active[self._active.index(decl.name):], decl.name]
            self.diags.error("E032", "pose extension cycle: " + " -> ".join(loop), decl.span)
            return None
        base = next((t for t in subtrees(decl.tree) if t.data == "base"), None)
        target = next((t for t in subtrees(decl.tree) if t.data == "target"), None)
        target_name = str(tokens(target)[0]) if target else None
        if target_name is not None and target_name not in self.table.body:
            self.diags.error("E030", f"unknown class `{target_name}`", span(decl.path, tokens(target)[0]),
                             did_you_mean(target_name, self.table.classes))
            return None
        chain: tuple[tuple[Entry, ...], ...] = ()
        if base is not None:
            base_tok = tokens(base)[0]
            base_name = str(base_tok)
            if base_name == REST:
                base_decl = None
            elif base_name not in self.table.pose:
                self.diags.error("E030", f"unknown pose `{base_name}`", span(decl.path, base_tok),
                                 did_you_mean(base_name, self.known()))
                return None
            else:
                self._active.append(decl.name)
                try:
                    base_decl = self.decl(base_name)
                finally:
                    self._active.pop()
                if base_decl is None:
                    return None
                chain = base_decl.chain
                if target_name is None:
                    target_name = base_decl.target
                elif base_decl.target is not None and base_decl.target not in self.bodies.lineage(target_name):
                    self.diags.error("E042", f"pose `{base_name}` is for {base_decl.target}; pose `{decl.name}` "
                                     f"is for {target_name}", span(decl.path, base_tok))
                    return None
        if target_name is None:
            self.diags.error("E044", f"pose `{decl.name}` does not say which class it is for", decl.span,
                             f"write `pose {decl.name} for CLASS {{ ... }}`")
            return None
        entries = tuple(self._entry(decl.path, item) for item in subtrees(decl.tree) if item.data == "pose_item")
        return PoseDecl(decl.name, target_name, (*chain, entries), decl.span)

    def _entry(self, path: str, item) -> Entry:
        angles: list[tuple[int, float, Span]] = []
        at = None
        for part in subtrees(item):
            if part.data == "axis_value":
                axis, tok = part.children
                value = units.quantity(str(tok), span(path, tok), units.ANGLE, self.diags)
                if value is not None:
                    angles.append((AXES.index(str(axis)), value, span(path, part)))
            else:
                vec = [units.quantity(str(t), span(path, t), units.LENGTH, self.diags) for t in part.children]
                if vec[0] is not None and vec[1] is not None and vec[2] is not None:
                    at = ((vec[0], vec[1], vec[2]), span(path, part))
        return Entry(str(item.children[0]), span(path, item), tuple(angles), at)

    # -- values for a body --------------------------------------------------------------
    def values(self, name: str, body: Body) -> PoseValues | None:
        key = (name, body.name)
        if key not in self._values:
            self._values[key] = self._compute(name, body)
        return self._values[key]

    def _compute(self, name: str, body: Body) -> PoseValues | None:
        angles = [list(s.rest) for s in body.segments]
        root_at = body.root_at
        if name == REST:
            return PoseValues(tuple(tuple(a) for a in angles), root_at)  # type: ignore[misc]
        decl = self.decl(name)
        if decl is None:
            return None
        ok = True
        named: dict[int, Entry] = {}
        for entries in decl.chain:
            for entry in entries:
                try:
                    i = body.index(entry.segment)
                except KeyError:
                    self.diags.error("E030", f"unknown segment `{entry.segment}` in pose `{name}`", entry.span,
                                     did_you_mean(entry.segment, body.names))
                    ok = False
                    continue
                named[i] = entry
                for axis, value, where in entry.angles:
                    angles[i][axis] = self._check(body, i, axis, value, where)
                if entry.at is not None:
                    if i != 0:
                        self.diags.error("E035", f"only the root takes `at`; `{entry.segment}` is placed by "
                                         "its parent", entry.at[1])
                        ok = False
                    else:
                        root_at = entry.at[0]
        for i, entry in named.items():
            if not self._check_lock(body, i, angles[i], entry.span):
                ok = False
        if not ok:
            return None
        return PoseValues(tuple(tuple(a) for a in angles), root_at)  # type: ignore[misc]

    def _check(self, body: Body, i: int, axis: int, value: float, where: Span) -> float:
        seg = body.segments[i]
        limit = seg.limits[axis]
        if limit is None or limit[0] - 1e-9 <= value <= limit[1] + 1e-9:
            return value
        message = (f"`{seg.name}` {AXES[axis]} {deg(value)} is outside its limit "
                   f"{deg(limit[0])}..{deg(limit[1])}")
        if self.clamp:
            clamped = min(max(value, limit[0]), limit[1])
            self.diags.warning("W040", message + f"; clamped to {deg(clamped)}", where)
            return clamped
        self.diags.error("E040", message, where, "pass `--clamp` to clamp out-of-range angles with a warning")
        return value

    def _check_lock(self, body: Body, i: int, angles: list[float], where: Span) -> bool:
        seg = body.segments[i]
        lock = seg.lock
        if lock is None or abs(angles[lock.axis]) <= 1e-12 or angles[lock.cond_axis] > lock.threshold:
            return True
        a, c = AXES[lock.axis], AXES[lock.cond_axis]
        message = (f"`{seg.name}` {a} {deg(angles[lock.axis])} breaks its lock: {a} is held at 0deg unless "
                   f"{c} > {deg(lock.threshold)} (here {c} is {deg(angles[lock.cond_axis])})")
        if self.clamp:
            angles[lock.axis] = 0.0
            self.diags.warning("W041", message + f"; {a} set to 0deg", where)
            return True
        self.diags.error("E041", message, where, f"bend {c} past {deg(lock.threshold)} first, or set {a} to 0deg")
        return False
