"""`tracker suit for human { ... }`: a body-tracking suit checked against its class (issue 5).

Each LED group names the segment whose distal joint it marks (the thesis's pairing of joints and
segments); a derived point is a segment's distal joint made from other points (`mid` of two).
Everything the later pipeline relies on is checked here: units, LED ids (0..127, the protocol's,
each in one group), segment names (with did-you-mean), and that no point is bound twice. A
marker set (issue 14) binds skin markers of a C3D or TRC file instead: each rides on a segment
at an offset in its frame, and is fed by one of the file's labels (by default its own name).
"""

from __future__ import annotations

from lark import Token, Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import Decl
from marionette_lang.compiler.syntax import span, subtrees, tokens
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body, Derived, LedGroup, Marker, Tracker
from marionette_lang.core.names import did_you_mean, label_key

MAX_LED = 127  # the wire protocol's 7-bit ids
FILTERS = ("lowpass",)
FUNCTIONS = {"mid": 2}  # name -> number of arguments


class Trackers:
    def __init__(self, bodies: Bodies, diags: Diagnostics):
        self.bodies, self.diags = bodies, diags

    def tracker(self, decl: Decl, classes: dict[str, Decl]) -> Tracker | None:
        path, tree = decl.path, decl.tree
        target = tokens(next(t for t in subtrees(tree) if t.data == "target"))[0]
        if str(target) not in classes:
            self.diags.error("E030", f"unknown class `{target}` for tracker `{decl.name}`", span(path, target),
                             did_you_mean(str(target), classes))
            return None
        body = self.bodies.get(str(target))
        if body is None:
            return None
        calibration, rate, lowpass, up = "", None, None, "z"
        block = next((self._block(path, t) for t in subtrees(tree) if t.data == "ids"), None)
        ok = block is not False
        groups: list[LedGroup] = []
        derived: list[Derived] = []
        owner: dict[int, int] = {}  # LED id -> line of the group that has it
        bound: set[int] = set()  # segments with a point
        for item in subtrees(tree):
            if item.data == "calibration":
                calibration = str(item.children[0])[1:-1]
            elif item.data == "rate":
                rate = units.token_quantity(path, item.children[0], units.RATE, self.diags)
                ok = ok and rate is not None
            elif item.data == "up":
                up = str(item.children[0])
                if up == "x":
                    self.diags.error("E140", "`up x`: a lab's up axis is z or y", span(path, item),
                                     "write `up z` (Vicon, Qualisys) or `up y` (OpenSim's TRC files)")
                    ok = False
            elif item.data == "lowpass":
                lowpass = self._filter(path, item)
                ok = ok and lowpass is not None
            elif item.data == "led":
                group = self._group(path, item, body, owner, block if isinstance(block, tuple) else None)
                if group is not None and group.segment in bound:
                    self.diags.error("E098", f"`{body.names[group.segment]}` already has an LED group",
                                     span(path, tokens(item)[-1]), "list all of a segment's LEDs in one group")
                    group = None
                ok = ok and group is not None
                if group is not None:
                    groups.append(group)
                    bound.add(group.segment)
        for item in (t for t in subtrees(tree) if t.data == "derive"):  # after every group: order is free
            point = self._derive(path, item, body, bound)
            ok = ok and point is not None
            if point is not None:
                derived.append(point)
                bound.add(point.segment)
        markers = self._markers(path, [t for t in subtrees(tree) if t.data == "marker"], body)
        ok = ok and markers is not None
        if not groups and not markers and ok:
            self.diags.error("E097", f"tracker `{decl.name}` binds no LEDs and no markers", decl.span,
                             "add `led ID ... -> SEGMENT` lines for a suit, or `marker NAME on SEGMENT at X Y Z` "
                             "lines for a C3D or TRC marker set")
            ok = False
        if not ok or markers is None:
            return None
        return Tracker(decl.name, body.class_name, calibration, path, rate, lowpass, tuple(groups), tuple(derived),
                       decl.span, markers, up, block if isinstance(block, tuple) else None)

    def _block(self, path: str, item: Tree) -> tuple[int, int] | bool:
        """`ids A..B`: the garment's block of LED ids on a stream shared with other performers (issue 16);
        False after an error."""
        ends = []
        for tok in item.children:
            assert isinstance(tok, Token)
            value = units.token_quantity(path, tok, units.COUNT, self.diags)
            if value is None:
                return False
            if not 0 <= int(value) <= MAX_LED:
                self.diags.error("E170", f"LED id {int(value)} is outside 0..{MAX_LED}", span(path, tok),
                                 "the tracker's wire protocol carries 7-bit LED ids")
                return False
            ends.append(int(value))
        if ends[1] < ends[0]:
            self.diags.error("E170", f"ids {ends[0]}..{ends[1]} end before they start", span(path, item),
                             f"write `ids {ends[1]}..{ends[0]}`")
            return False
        return ends[0], ends[1]

    def _markers(self, path: str, items: list[Tree], body: Body) -> tuple[Marker, ...] | None:
        """The marker set: each name and each file label once (labels compared as they are matched,
        ignoring case), a segment of the class, lengths for the offset, a positive weight."""
        out: list[Marker] = []
        names: dict[str, int] = {}
        labels: dict[str, str] = {}
        ok = True
        for item in items:
            name_tok, seg_tok, *xyz = item.children[:5]
            assert isinstance(name_tok, Token) and isinstance(seg_tok, Token)
            name = str(name_tok)
            segment = self._segment(path, seg_tok, body)
            offset = [units.token_quantity(path, t, units.LENGTH, self.diags) for t in xyz]  # type: ignore[arg-type]
            weight, label = 1.0, name
            for opt in subtrees(item):
                tok = opt.children[0]
                assert isinstance(tok, Token)
                if opt.data == "marker_weight":
                    value = units.token_quantity(path, tok, units.FACTOR, self.diags)
                    if value is not None and not value > 0:
                        self.diags.error("E140", f"marker `{name}` has weight {value:g}", span(path, tok),
                                         "a weight is positive: leave a marker out rather than weigh it 0")
                        value = None
                    weight = value if value is not None else -1.0
                else:
                    label = str(tok)[1:-1]
                    if not label.strip():
                        self.diags.error("E140", f"marker `{name}` has an empty label", span(path, tok),
                                         "name the C3D or TRC point that feeds it, e.g. `label \"LASI\"`")
                        weight = -1.0
            if name in names:
                self.diags.error("E140", f"marker `{name}` is declared twice (first on line {names[name]})",
                                 span(path, name_tok), "give each marker one line")
                ok = False
                continue
            names[name] = name_tok.line or 1
            key = label_key(label)
            if key in labels:
                self.diags.error("E140", f"markers `{labels[key]}` and `{name}` are both fed by label `{label}`",
                                 span(path, item), "a file's point feeds one marker: rename one, or give it "
                                 "`label \"...\"` naming its own point")
                ok = False
                continue
            labels[key] = name
            if segment is None or any(v is None for v in offset) or weight < 0:
                ok = False
                continue
            x, y, z = (float(v) for v in offset if v is not None)
            out.append(Marker(name, segment, (x, y, z), weight, label, span(path, item)))
        return tuple(out) if ok else None

    def _filter(self, path: str, item: Tree) -> float | None:
        kind, cutoff = item.children
        assert isinstance(kind, Token) and isinstance(cutoff, Token)
        if str(kind) not in FILTERS:
            self.diags.error("E097", f"unknown filter `{kind}`", span(path, kind),
                             did_you_mean(str(kind), FILTERS) or "write `filter lowpass 6Hz`")
            return None
        return units.token_quantity(path, cutoff, units.RATE, self.diags)

    def _segment(self, path: str, tok: Token, body: Body) -> int | None:
        if str(tok) not in body.names:
            self.diags.error("E030", f"unknown segment `{tok}` of {body.name}", span(path, tok),
                             did_you_mean(str(tok), body.names))
            return None
        return body.index(str(tok))

    def _group(self, path: str, item: Tree, body: Body, owner: dict[int, int],
               block: tuple[int, int] | None) -> LedGroup | None:
        *ids, seg_tok = tokens(item)
        segment = self._segment(path, seg_tok, body)
        out: list[int] = []
        for tok in ids:
            value = units.token_quantity(path, tok, units.COUNT, self.diags)
            if value is None:
                return None
            led = int(value)
            if not 0 <= led <= MAX_LED:
                self.diags.error("E098", f"LED id {led} is outside 0..{MAX_LED}", span(path, tok),
                                 "the tracker's wire protocol carries 7-bit LED ids")
                return None
            if block is not None and not block[0] <= led <= block[1]:
                self.diags.error("E170", f"LED {led} is outside the tracker's `ids {block[0]}..{block[1]}`",
                                 span(path, tok), "a garment sends only the ids of its block: renumber the LED, "
                                 "or widen `ids`")
                return None
            if led in owner:
                self.diags.error("E098", f"LED {led} is already in the group on line {owner[led]}", span(path, tok),
                                 "an LED belongs to one group")
                return None
            owner[led] = tok.line or 1
            out.append(led)
        return None if segment is None else LedGroup(tuple(out), segment, span(path, item))

    def _derive(self, path: str, item: Tree, body: Body, bound: set[int]) -> Derived | None:
        target, function, *args = tokens(item)
        if str(function) not in FUNCTIONS:
            self.diags.error("E099", f"unknown function `{function}`", span(path, function),
                             did_you_mean(str(function), FUNCTIONS) or "derived points use `mid(a, b)`")
            return None
        if len(args) != FUNCTIONS[str(function)]:
            self.diags.error("E099", f"`{function}` takes {FUNCTIONS[str(function)]} points, not {len(args)}",
                             span(path, item))
            return None
        segment = self._segment(path, target, body)
        if segment is not None and segment in bound:
            self.diags.error("E099", f"`{target}` already has a point (an LED group or another derive)",
                             span(path, target), "derive only points no LED group marks")
            return None
        indices = [self._segment(path, a, body) for a in args]
        if segment is None or any(i is None for i in indices):
            return None
        return Derived(segment, str(function), tuple(i for i in indices if i is not None), span(path, item))
