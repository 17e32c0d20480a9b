"""Poses: partial joint angles for a class, resolved per body and checked against limits.

A pose names only what changes; everything else keeps the rest angle (or, for an
extending pose, its base's value). `rest` is built in. Limits and locks are checked
where a pose meets a body; with `clamp` a violation is clamped and becomes a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from lark import Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import Decl, Table
from marionette_lang.compiler.syntax import span, subtrees, tokens
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import AXES, Body, PoseValues
from marionette_lang.core.names import did_you_mean, resolve_order

REST = "rest"
AXIS_LETTERS = "".join(AXES)  # "xyz": a letter's index is its axis


class Entry(NamedTuple):
    """One line of a pose. Spans are made from its nodes only when there is an error, and
    the values refer to them by position, so they hold no objects the garbage collector
    has to follow (a large source has tens of thousands of these)."""

    segment: str
    path: str
    item: Tree  # the pose_item
    angles: tuple[int | float, ...]  # flat (axis, value, k): item.children[k] is the axis_value
    at: tuple[tuple[float, float, float], int] | None  # the translation and its child index

    @property
    def span(self) -> Span:
        return span(self.path, self.item)

    def part_span(self, k: int) -> Span:
        return span(self.path, self.item.children[k])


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
        # (pose, class) -> angles and `root at` (None: the body's): a class and its species
        # share rest angles, limits and locks, so they resolve a pose alike.
        self._resolved: dict[tuple[str, str], tuple[tuple[tuple[float, float, float], ...],
                                                    tuple[float, float, float] | None] | None] = {}
        self._index: dict[str, dict[str, int]] = {}

    def decl(self, name: str) -> PoseDecl | None:
        if name not in self._decls:
            if not self._active:  # outermost: bases first, so a long chain of poses needs no deep recursion
                for base in resolve_order(name, self._unresolved_base):
                    self.decl(base)
            self._decls[name] = self._read(self.table.pose[name])
        return self._decls[name]

    def _unresolved_base(self, name: str) -> str | None:
        base = next((t for t in subtrees(self.table.pose[name].tree) if t.data == "base"), None)
        if base is None:
            return None
        base_name = str(tokens(base)[0])
        return base_name if base_name in self.table.pose and base_name not in self._decls else None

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

    def _entry(self, path: str, item: Tree) -> Entry:
        angles: list[int | float] = []
        at = None
        quantity, diags, angle_of = units.token_quantity, self.diags, units.known(units.ANGLE)
        children = item.children
        for k in range(1, len(children)):  # after the segment name: axis_value and at nodes
            part = children[k]
            if part.data == "axis_value":
                axis, tok = part.children
                value = angle_of.get(str(tok))
                if value is None:
                    value = quantity(path, tok, units.ANGLE, diags)
                if value is not None:
                    angles += (AXIS_LETTERS.index(axis), value, k)
            else:
                vec = [quantity(path, t, units.LENGTH, diags) for t in part.children]
                if vec[0] is not None and vec[1] is not None and vec[2] is not None:
                    at = ((vec[0], vec[1], vec[2]), k)
        return Entry(str(item.children[0]), path, item, tuple(angles), at)

    # -- values for a body --------------------------------------------------------------
    def values(self, name: str, body: Body) -> PoseValues | None:
        key = (name, body.name)
        if key not in self._values:
            self._values[key] = self._compute(name, body)
        return self._values[key]

    def named(self, name: str, body: Body) -> frozenset[int]:
        """The segments a pose sets, through its base poses (a line naming the root, with angles or
        `at`, sets the root): what a script keying it drives (docs/motion.md, "Layers"). `rest` sets
        none; names the body lacks are the errors `values` reports."""
        decl = self.decl(name) if name != REST else None
        if decl is None:
            return frozenset()
        index = {seg.name: i for i, seg in enumerate(body.segments)}
        return frozenset(index[e.segment] for entries in decl.chain for e in entries if e.segment in index)

    def _compute(self, name: str, body: Body) -> PoseValues | None:
        if name == REST:
            return PoseValues(tuple(s.rest for s in body.segments), body.root_at)
        key = (name, body.class_name)
        if key not in self._resolved:
            self._resolved[key] = self._resolve(name, body)
        resolved = self._resolved[key]
        if resolved is None:
            return None
        angles, root_at = resolved
        return PoseValues(angles, body.root_at if root_at is None else root_at)

    def _resolve(self, name: str, body: Body) -> tuple[tuple[tuple[float, float, float], ...],
                                                       tuple[float, float, float] | None] | None:
        decl = self.decl(name)
        if decl is None:
            return None
        index = self._index.get(body.class_name)
        if index is None:
            index = self._index[body.class_name] = {}
            for i, seg in enumerate(body.segments):
                index.setdefault(seg.name, i)
        ok = True
        root_at = None
        segments = body.segments
        named: dict[int, Entry] = {}
        changed: dict[int, list[float]] = {}  # the angles of the segments the pose names
        for entries in decl.chain:
            for entry in entries:
                i = index.get(entry.segment)
                if i is None:
                    self.diags.error("E030", f"unknown segment `{entry.segment}` in pose `{name}`", entry.span,
                                     did_you_mean(entry.segment, body.names))
                    ok = False
                    continue
                named[i] = entry
                seg = segments[i]
                row = changed.get(i)
                if row is None:
                    row = changed[i] = list(seg.rest)
                angles = entry.angles
                for n in range(0, len(angles), 3):
                    axis, value = angles[n], angles[n + 1]
                    limit = seg.limits[axis]
                    if limit is not None and not limit[0] - 1e-9 <= value <= limit[1] + 1e-9:
                        value = self.check_angle(body, i, axis, value, entry, angles[n + 2])
                    row[axis] = value
                if entry.at is not None:
                    if i != 0:
                        self.diags.error("E035", f"only the root takes `at`; `{entry.segment}` is placed by "
                                         "its parent", entry.part_span(entry.at[1]))
                        ok = False
                    else:
                        root_at = entry.at[0]
        for i, entry in named.items():
            if segments[i].lock is not None and not self._check_lock(body, i, changed[i], entry):
                ok = False
        if not ok:
            return None
        angles = [s.rest for s in body.segments]
        for i, row in changed.items():
            angles[i] = (row[0], row[1], row[2])
        return tuple(angles), root_at

    def check_angle(self, body: Body, i: int, axis: int, value: float, entry: Entry, k: int) -> float:
        seg = body.segments[i]
        limit = seg.limits[axis]
        if limit is None or limit[0] - 1e-9 <= value <= limit[1] + 1e-9:
            return value
        where = entry.part_span(k)
        message = (f"`{seg.name}` {AXES[axis]} {deg(value)} is outside its limit "
                   f"{deg(limit[0])}..{deg(limit[1])}")
        if self.clamp:
            clamped = min(max(value, limit[0]), limit[1])
            self.diags.warning("W040", message + f"; clamped to {deg(clamped)}", where)
            return clamped
        self.diags.error("E040", message, where, "pass `--clamp` to clamp out-of-range angles with a warning")
        return value

    def _check_lock(self, body: Body, i: int, angles: list[float], entry: Entry) -> bool:
        seg = body.segments[i]
        lock = seg.lock
        if lock is None or abs(angles[lock.axis]) <= 1e-12 or angles[lock.cond_axis] > lock.threshold:
            return True
        a, c = AXES[lock.axis], AXES[lock.cond_axis]
        where = entry.span
        message = (f"`{seg.name}` {a} {deg(angles[lock.axis])} breaks its lock: {a} is held at 0deg unless "
                   f"{c} > {deg(lock.threshold)} (here {c} is {deg(angles[lock.cond_axis])})")
        if self.clamp:
            angles[lock.axis] = 0.0
            self.diags.warning("W041", message + f"; {a} set to 0deg", where)
            return True
        self.diags.error("E041", message, where, f"bend {c} past {deg(lock.threshold)} first, or set {a} to 0deg")
        return False
