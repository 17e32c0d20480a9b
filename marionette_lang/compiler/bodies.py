"""Bodies: classes with inheritance, species with scaling, checked segment trees.

A class body is read into a table of segment declarations that a derived class
overrides attribute by attribute; the table then becomes a `Body` whose segments are
in joint order (DFS from the root, siblings in declaration order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from lark import Token, Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.declarations import Decl, Table
from marionette_lang.compiler.syntax import span, subtrees, tokens
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import AXES, Body, Lock, Segment
from marionette_lang.core.names import did_you_mean, resolve_order

DEFAULT_RADIUS = 0.05
FULL_CIRCLE = 2 * math.pi - 1e-9
DIMENSIONS = {"length", "radius"}  # what a species may set on a segment
_ZERO = (0.0, 0.0, 0.0)
_FREE = (None, None, None)  # no limit on any axis


@dataclass
class SegDecl:
    """One segment's attributes as merged so far, with the spans diagnostics point at. The parent
    keeps its token and file, whose span is made only for a diagnostic (`parent_span`): a large
    class makes 100,000 of them, and a span each was a fifth of its bodies stage."""

    name: str
    span: Span
    parent: tuple[str, str, Token] | None = None  # (name, path, token)
    length: float | None = None
    radius: float | None = None
    rest: dict[int, tuple[float, Span]] = field(default_factory=dict)
    limits: dict[int, tuple[float, float, Span]] = field(default_factory=dict)
    lock: Lock | None = None

    def parent_span(self) -> Span:
        assert self.parent is not None
        return span(self.parent[1], self.parent[2])


@dataclass
class BodyDecl:
    segments: dict[str, SegDecl]
    stature: float | None = None
    default_radius: float | None = None
    root_at: tuple[tuple[float, float, float], Span] | None = None


class Bodies:
    """Resolves bodies on demand, memoised, so each is checked (and reported) once."""

    def __init__(self, table: Table, diags: Diagnostics):
        self.table = table
        self.diags = diags
        self._decls: dict[str, BodyDecl | None] = {}
        self._bodies: dict[str, Body | None] = {}
        self._lineage: dict[str, tuple[str, ...]] = {}
        self._active: list[str] = []
        self._own_root_at: dict[str, tuple[float, float, float]] = {}  # as each body wrote it

    def get(self, name: str) -> Body | None:
        if name not in self._bodies:
            self._bodies[name] = self._build(name)
        return self._bodies[name]

    def lineage(self, name: str) -> tuple[str, ...]:
        """The class (or a species' class) and its ancestors, nearest first."""
        body = self.get(name)
        return body.lineage if body else (name,)

    def all(self) -> list[Body]:
        return [b for n in self.table.body if (b := self.get(n)) is not None]

    # -- class and species tables -------------------------------------------------
    def _decl(self, name: str) -> BodyDecl | None:
        if name in self._decls:
            return self._decls[name]
        if not self._active:  # outermost: ancestors first, so a long chain of classes needs no deep recursion
            for ancestor in resolve_order(name, self._unresolved_base):
                self._decl(ancestor)
        decl = self.table.body[name]
        if name in self._active:
            loop = [*self._active[self._active.index(name):], name]
            self.diags.error("E032", "class inheritance cycle: " + " -> ".join(loop), decl.span)
            return None
        self._active.append(name)
        try:
            result = self._read_decl(decl)
        finally:
            self._active.pop()
        self._decls[name] = result
        return result

    def _unresolved_base(self, name: str) -> str | None:
        base = self._base(self.table.body[name])
        if base is None or base[0] in self._decls or base[0] not in self.table.body:
            return None
        return base[0] if self.table.body[base[0]].kind == "class" else None

    def _base(self, decl: Decl) -> tuple[str, Span] | None:
        base = next((t for t in subtrees(decl.tree) if t.data == "base"), None)
        if base is None:
            return None
        tok = tokens(base)[0]
        return str(tok), span(decl.path, tok)

    def _read_decl(self, decl: Decl) -> BodyDecl | None:
        base = self._base(decl)
        if base is None:
            inherited = BodyDecl(segments={})
            lineage: tuple[str, ...] = (decl.name,)
        else:
            base_name, base_span = base
            base_decl = self.table.body.get(base_name)
            if base_decl is None:
                self.diags.error("E030", f"unknown class `{base_name}`", base_span,
                                 did_you_mean(base_name, self.table.classes))
                return None
            if base_decl.kind != "class":
                self.diags.error("E030", f"`{base_name}` is a species; a {decl.kind} extends a class",
                                 base_span, "species are instantiable variants and cannot be extended")
                return None
            parent = self._decl(base_name)
            if parent is None:
                return None
            inherited = BodyDecl({k: replace(v, rest=dict(v.rest), limits=dict(v.limits))
                                  for k, v in parent.segments.items()},
                                 parent.stature, parent.default_radius, parent.root_at)
            lineage = (decl.name, *self._lineage[base_name])
        self._lineage[decl.name] = lineage
        return self._apply_items(decl, inherited)

    def _apply_items(self, decl: Decl, body: BodyDecl) -> BodyDecl:
        path, diags, species = decl.path, self.diags, decl.kind == "species"
        own: set[str] = set()
        segments = body.segments
        lengths = units.known(units.LENGTH)
        for item in subtrees(decl.tree):
            data = item.data  # segments first: a large class is mostly segments
            if data == "segment" and not species:
                name = str(item.children[0])
                if name not in own and name != "root":  # a class's segment stated once: most lines of a large class
                    own.add(name)
                    seg = segments.get(name)
                    if seg is None:
                        seg = segments[name] = SegDecl(name, span(path, item))
                    for attr in item.children:  # `_apply_attrs`, with its common cases inline
                        if not isinstance(attr, Tree):
                            continue  # the segment's name
                        kind = attr.data
                        if kind == "parent":
                            tok = attr.children[0]
                            seg.parent = (str(tok), path, tok)
                        elif kind == "length" or kind == "radius":
                            tok = attr.children[0]
                            value = lengths.get(str(tok))  # a text seen before: well-formed, its value known
                            self._dimension(decl, seg, attr, self._number(path, tok, units.LENGTH)
                                            if value is None else value)
                        else:
                            self._apply_attr(decl, body, seg, attr, False)
                    continue
            if data in ("segment", "root_decl"):
                name = "root" if data == "root_decl" else str(item.children[0])
                if name in own:
                    diags.error("E031", f"segment `{name}` is declared twice in {decl.kind} `{decl.name}`",
                                span(path, item), "state each segment once; attributes go on one line")
                    continue
                own.add(name)
                if data == "segment" and name == "root":
                    diags.error("E035", "`root` is implicit; configure it with a `root` line", span(path, item),
                                "for example `root rest at 0m 0m 0.9m`")
                    continue
                seg = body.segments.get(name)
                if seg is None:
                    if species:
                        diags.error("E033", f"species `{decl.name}` adds segment `{name}`", span(path, item),
                                    "a species sets dimensions only; add segments in a class that extends it")
                        continue
                    seg = body.segments[name] = SegDecl(name, span(path, item))
                self._apply_attrs(decl, body, seg, item, species)
            elif data == "stature":
                body.stature = self._number(path, item.children[0], units.LENGTH)
                if body.stature is not None and body.stature <= 0:
                    diags.error("E039", "a stature must be positive", span(path, item))
            elif data == "default_radius":
                body.default_radius = self._number(path, item.children[0], units.LENGTH)
                if body.default_radius is not None and body.default_radius < 0:
                    diags.error("E037", "a radius cannot be negative", span(path, item))
                    body.default_radius = None
            # `base` was read by _read_decl; `scale` is read by _build for species
        return body

    def _apply_attrs(self, decl: Decl, body: BodyDecl, seg: SegDecl, item: Tree, species: bool) -> None:
        for attr in item.children:
            if isinstance(attr, Tree):  # not the segment's name
                self._apply_attr(decl, body, seg, attr, species)

    def _dimension(self, decl: Decl, seg: SegDecl, attr: Tree, value: float | None) -> None:
        """A segment's length or radius, `value` as read from `attr` (None where it was reported)."""
        if value is not None and value < 0:
            self.diags.error("E037", f"a {attr.data} cannot be negative", span(decl.path, attr))
        # A bad value was reported; it still counts as stated (no "has no length" after it).
        setattr(seg, attr.data, value if value is not None and value >= 0 else 0.0)

    def _apply_attr(self, decl: Decl, body: BodyDecl, seg: SegDecl, attr: Tree, species: bool) -> None:
        path = decl.path
        root = seg.name == "root"
        kind = attr.data
        if species and kind not in DIMENSIONS and not (root and kind == "rest_at"):
            self.diags.error("E034", f"species `{decl.name}` sets `{kind.replace('_', ' ')}` of `{seg.name}`",
                             span(path, attr), "a species sets dimensions only (length, radius, stature, scale)")
            return
        if root and kind in ("parent", "length"):
            self.diags.error("E035", f"the root has no {kind}", span(path, attr),
                             "the root is the figure's connection to the world")
            return
        if kind == "parent":
            tok = attr.children[0]
            seg.parent = (str(tok), path, tok)
            return
        if kind in ("length", "radius"):
            self._dimension(decl, seg, attr, self._number(path, attr.children[0], units.LENGTH))
            return
        where = span(path, attr)
        if kind == "rest":
            for av in subtrees(attr):
                axis, tok = av.children
                value = self._number(path, tok, units.ANGLE)
                if value is not None:
                    seg.rest[AXES.index(str(axis))] = (value, span(path, av))
        elif kind == "rest_at":
            vec = [self._number(path, t, units.LENGTH) for t in attr.children]
            if seg.name != "root":
                self.diags.error("E035", "only the root has a rest translation", where,
                                 "segments are placed by their parent's length")
            elif vec[0] is not None and vec[1] is not None and vec[2] is not None:
                body.root_at = ((vec[0], vec[1], vec[2]), where)
                self._own_root_at[decl.name] = body.root_at[0]
        elif kind == "limit":
            for ar in subtrees(attr):
                axis, lo_tok, hi_tok = ar.children
                lo = self._number(path, lo_tok, units.ANGLE)
                hi = self._number(path, hi_tok, units.ANGLE)
                if lo is None or hi is None:
                    continue
                if lo > hi:
                    self.diags.error("E037", f"limit {axis} {lo_tok}..{hi_tok} has its low end above its high end",
                                     span(path, ar), f"write `{axis} {hi_tok}..{lo_tok}`")
                    continue
                seg.limits[AXES.index(str(axis))] = (lo, hi, span(path, ar))
        elif kind == "lock":
            axis, cond, thr = attr.children
            value = self._number(path, thr, units.ANGLE)
            if value is not None:
                seg.lock = Lock(AXES.index(str(axis)), AXES.index(str(cond)), value, where)

    def _number(self, path: str, tok: Token, kind: str) -> float | None:
        return units.token_quantity(path, tok, kind, self.diags)

    # -- resolved bodies ----------------------------------------------------------
    def _build(self, name: str) -> Body | None:
        decl = self.table.body.get(name)
        if decl is None:
            return None
        body_decl = self._decl(name)
        if body_decl is None:
            return None
        lineage = self._lineage[name]
        if decl.kind == "species":
            return self._species(decl, body_decl, lineage)
        return self._finish(decl, body_decl, lineage, name)

    def _species(self, decl: Decl, body_decl: BodyDecl, lineage: tuple[str, ...]) -> Body | None:
        class_name = lineage[1]
        class_body = self.get(class_name)
        if class_body is None:
            return None
        factor = self._species_factor(decl, body_decl, class_body)
        stated = self._stated(decl)
        segs = []
        for seg in class_body.segments:
            length, radius = stated.get((seg.name, "length")), stated.get((seg.name, "radius"))
            segs.append(replace(seg, length=seg.length * factor if length is None else length,
                                radius=seg.radius * factor if radius is None else radius))
        own_root = self._own_root_at.get(decl.name)
        root_at = own_root if own_root else tuple(v * factor for v in class_body.root_at)
        if not all(math.isfinite(v) for v in (*root_at, *(x for s in segs for x in (s.length, s.radius)))):
            self.diags.error("E039", f"species `{decl.name}` scales its class by {factor:g}, "
                             "beyond the range of numbers", decl.span, "check the stature or scale")
            return None
        return Body(decl.name, "species", class_name, class_body.lineage, tuple(segs),
                    root_at,  # type: ignore[arg-type]
                    body_decl.stature if body_decl.stature is not None else class_body.stature, decl.span)

    def _stated(self, decl: Decl) -> dict[tuple[str, str], float]:
        """Lengths and radii a species writes itself: taken as written, unscaled."""
        out: dict[tuple[str, str], float] = {}
        for item in subtrees(decl.tree):
            if item.data != "segment":
                continue
            for attr in subtrees(item):
                if attr.data in DIMENSIONS:
                    value = units.quantity(str(attr.children[0]), span(decl.path, attr), units.LENGTH,
                                           Diagnostics())
                    if value is not None:
                        out[(str(item.children[0]), attr.data)] = value
        return out

    def _species_factor(self, decl: Decl, body_decl: BodyDecl, class_body: Body) -> float:
        stature = next((t for t in subtrees(decl.tree) if t.data == "stature"), None)
        scale = next((t for t in subtrees(decl.tree) if t.data == "scale"), None)
        if stature is not None and scale is not None:
            self.diags.error("E039", f"species `{decl.name}` states both stature and scale",
                             span(decl.path, scale), "state one: stature scales by S / the class's stature")
            return 1.0
        if scale is not None:
            k = self._number(decl.path, scale.children[0], units.FACTOR)
            if k is not None and k <= 0:
                self.diags.error("E039", "a scale must be positive", span(decl.path, scale))
                return 1.0
            return 1.0 if k is None else k
        if stature is not None and body_decl.stature is not None:
            if class_body.stature is None:
                self.diags.error("E039", f"class `{class_body.name}` has no stature to scale from",
                                 span(decl.path, stature), "give the class a `stature`, or use `scale K`")
                return 1.0
            if body_decl.stature <= 0 or class_body.stature <= 0:
                return 1.0  # reported where the stature is written
            return body_decl.stature / class_body.stature
        return 1.0

    def _finish(self, decl: Decl, body_decl: BodyDecl, lineage: tuple[str, ...], name: str) -> Body | None:
        diags = self.diags
        segs = body_decl.segments
        root = segs.get("root") or SegDecl("root", decl.span)
        ok = True
        children: dict[str, list[str]] = {}  # only names that have children: no list per leaf
        for seg in segs.values():
            if seg.name == "root":
                continue
            parent = seg.parent
            if parent is None:
                diags.error("E036", f"segment `{seg.name}` has no parent", seg.span,
                            "add `parent NAME` (`parent root` attaches it to the figure's root)")
                ok = False
            else:
                above = parent[0]
                if above in segs or above == "root":
                    below = children.get(above)
                    if below is None:
                        children[above] = [seg.name]
                    else:
                        below.append(seg.name)
                else:
                    diags.error("E030", f"unknown parent `{above}` of segment `{seg.name}`", seg.parent_span(),
                                did_you_mean(above, ["root", *segs]))
                    ok = False
            if seg.length is None:
                diags.error("E038", f"segment `{seg.name}` has no length", seg.span,
                            "add `length 0cm` for a joint with no extent")
                ok = False
        if not ok:
            return None
        order: list[str] = []
        stack = ["root"]
        while stack:
            n = stack.pop()
            order.append(n)
            below = children.get(n)
            if below is not None:
                stack.extend(reversed(below))
        if len(order) != len(segs) + ("root" not in segs):  # each name is placed once at most: some are not, in a cycle
            placed = set(order)  # a set: a list's `in` would make a long chain cost its length squared
            self._report_cycles([n for n in segs if n not in placed and n != "root"], segs)
            return None
        default_radius = body_decl.default_radius if body_decl.default_radius is not None else DEFAULT_RADIUS
        index = {n: i for i, n in enumerate(order)}
        out: list[Segment] = [self._segment(root, index, default_radius)]
        add = out.append
        for n in order[1:]:
            seg = segs[n]
            if seg.rest or seg.limits or seg.lock is not None:
                add(self._segment(seg, index, default_radius))
            else:  # most segments: nothing to check (`_segment`'s first case, without the call)
                radius = seg.radius
                add(Segment(n, index[seg.parent[0]], seg.length, default_radius if radius is None else radius,  # type: ignore[index,arg-type]
                            _ZERO, _FREE, None, seg.span))
        root_at = body_decl.root_at[0] if body_decl.root_at else (0.0, 0.0, 0.0)
        return Body(name, "class", name, lineage, tuple(out), root_at, body_decl.stature, decl.span)

    def _report_cycles(self, missing: list[str], segs: dict[str, SegDecl]) -> None:
        reported: set[str] = set()
        for start in missing:
            if start in reported:
                continue
            path_: list[str] = []
            on_path: set[str] = set()  # beside the list, so a long loop is walked in linear time
            n = start
            while n not in on_path:
                path_.append(n)
                on_path.add(n)
                n = segs[n].parent[0]  # type: ignore[index]
            loop = [*path_[path_.index(n):], n]
            reported.update(loop)
            first = segs[loop[0]]
            assert first.parent is not None
            names = " -> ".join(f"`{x}`" for x in loop)
            self.diags.error("E032", f"segment cycle: {names} never reaches the root", first.parent_span(),
                             "every chain of parents must end at `root`")

    def _segment(self, seg: SegDecl, index: dict[str, int], default_radius: float) -> Segment:
        parent = -1 if seg.name == "root" or seg.parent is None else index[seg.parent[0]]
        length = seg.length if seg.length is not None else 0.0
        radius = seg.radius if seg.radius is not None else default_radius
        if not seg.rest and not seg.limits and seg.lock is None:  # most segments: nothing to check
            return Segment(seg.name, parent, length, radius, _ZERO, _FREE, None, seg.span)
        rest = tuple(seg.rest[a][0] if a in seg.rest else 0.0 for a in range(3))
        limits: list[tuple[float, float] | None] = []
        for a in range(3):
            lim = seg.limits.get(a)
            limits.append(None if lim is None or lim[1] - lim[0] >= FULL_CIRCLE else (lim[0], lim[1]))
            if lim is not None and limits[a] is not None and not (lim[0] - 1e-9 <= rest[a] <= lim[1] + 1e-9):
                where = seg.rest[a][1] if a in seg.rest else lim[2]
                self.diags.error("E043", f"rest angle {AXES[a]} {math.degrees(rest[a]):g}deg of `{seg.name}` is "
                                 f"outside its limit {math.degrees(lim[0]):g}deg..{math.degrees(lim[1]):g}deg",
                                 where, "the rest pose must lie inside the joint's limits")
        if seg.lock is not None:
            lk = seg.lock
            if abs(rest[lk.axis]) > 1e-12 and not rest[lk.cond_axis] > lk.threshold:
                self.diags.error("E041", f"rest pose of `{seg.name}` breaks its lock", lk.span)
        return Segment(seg.name, parent, length, radius, rest, tuple(limits),  # type: ignore[arg-type]
                       seg.lock, seg.span)
