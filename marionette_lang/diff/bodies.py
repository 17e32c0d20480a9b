"""Classes and species compared segment by segment, each change reported once, where it is made.

Bodies in the IR are resolved: a species carries its class's segments scaled, a derived class
its base's. A change to `human` would otherwise reappear under every species and subclass of
it, so a change a body merely inherits (it tracked its class's value in both versions, or kept
the same ratio to it) is left to the class's lines. A species whose stature or scale changed
has every length and radius scaled by one factor: that is one line, not one per segment.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from marionette_lang.core.ir import AXES, Body, Segment
from marionette_lang.diff.text import arrow, cm, deg, num, same, vec

Value = object
DIMENSIONS = ("length", "radius")
Change = tuple[str, str, Value, Value, str]  # (segment, attribute, old, new, text)
MIN_SCALED = 3  # this many lengths and radii scaled alike read better as one line


def close(a: Value, b: Value) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return same(a, b)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(close(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _limit(value: Value) -> str:
    if value is None:
        return "free"
    lo, hi = value  # type: ignore[misc]
    return f"{deg(lo)}..{deg(hi)}"


def _lock(value: Value) -> str:
    if value is None:
        return "none"
    axis, cond, threshold = value  # type: ignore[misc]
    return f"{AXES[axis]} unless {AXES[cond]} > {deg(threshold)}"


def attributes(seg: Segment, body: Body) -> list[tuple[str, Value, Callable[[Value], str]]]:
    """A segment's comparable attributes in the order lines are printed, each with its printer."""
    parent = body.segments[seg.parent].name if seg.parent >= 0 else "none"
    lock = None if seg.lock is None else (seg.lock.axis, seg.lock.cond_axis, seg.lock.threshold)
    out: list[tuple[str, Value, Callable[[Value], str]]] = [
        ("parent", parent, str), ("length", seg.length, cm), ("radius", seg.radius, cm)]  # type: ignore[list-item]
    out += [(f"rest {AXES[a]}", seg.rest[a], deg) for a in range(3)]  # type: ignore[misc]
    out += [(f"limit {AXES[a]}", seg.limits[a], _limit) for a in range(3)]
    out.append(("lock", lock, _lock))
    return out


def _values(body: Body | None, name: str) -> dict[str, Value] | None:
    if body is None or name not in body.names:
        return None
    return {k: v for k, v, _ in attributes(body.segments[body.index(name)], body)}


def _inherited(attr: str, old: Value, new: Value, base_old: Value, base_new: Value) -> bool:
    """Whether a body's change of `attr` is its base's: it followed the base in both versions."""
    if close(base_old, base_new):
        return False
    if close(old, base_old) and close(new, base_new):
        return True
    if attr in DIMENSIONS and base_old and base_new:
        return same(old / base_old, new / base_new)  # type: ignore[operator]
    return False


def base_of(body: Body) -> str | None:
    """The body a body inherits from: a species' class, a derived class's base."""
    if body.kind == "species":
        return body.class_name
    return body.lineage[1] if len(body.lineage) > 1 else None


def body_changes(a: Body, b: Body, old: dict[str, Body], new: dict[str, Body]) -> list[str]:
    lines: list[str] = []
    if a.kind != b.kind:
        lines.append(f"kind {arrow(a.kind, b.kind)}")
    word = "class" if b.kind == "species" else "base"
    if base_of(a) != base_of(b):
        lines.append(f"{word} {arrow(base_of(a) or 'none', base_of(b) or 'none')}")
    base_name = base_of(b) if base_of(a) == base_of(b) else None
    base_old, base_new = (old.get(base_name), new.get(base_name)) if base_name else (None, None)
    if not close(a.stature, b.stature):
        lines.append(f"stature {arrow(cm(a.stature) if a.stature else 'none', cm(b.stature) if b.stature else 'none')}")
    if not close(a.root_at, b.root_at) and not (
            base_old and base_new and all(close(x, y) or _inherited("length", x, y, p, q) for x, y, p, q in
                                          zip(a.root_at, b.root_at, base_old.root_at, base_new.root_at, strict=True))):
        lines.append(f"root at {arrow(vec(a.root_at, 'cm'), vec(b.root_at, 'cm'))}")
    return lines + _segments(a, b, base_old, base_new)


def _segments(a: Body, b: Body, base_old: Body | None, base_new: Body | None) -> list[str]:
    changes: list[Change] = []
    has_base = base_old is not None and base_new is not None
    for name in sorted(set(a.names) | set(b.names)):
        va, vb = _values(a, name), _values(b, name)
        pa, pb = _values(base_old, name), _values(base_new, name)
        if va is None or vb is None:
            if has_base and (pa is None) == (va is None) and (pb is None) == (vb is None):
                continue  # the base added or removed it too
            if va is None:
                seg = b.segments[b.index(name)]
                changes.append((name, "", None, None, f"added (parent {vb['parent']}, length {cm(seg.length)})"))
            else:
                changes.append((name, "", None, None, "removed"))
            continue
        printers = {k: p for k, _, p in attributes(b.segments[b.index(name)], b)}
        for attr, old_value in va.items():
            new_value = vb[attr]
            if close(old_value, new_value):
                continue
            if pa is not None and pb is not None and _inherited(attr, old_value, new_value, pa[attr], pb[attr]):
                continue
            show = printers[attr]
            changes.append((name, attr, old_value, new_value, f"{attr} {arrow(show(old_value), show(new_value))}"))
    head, changes = _scaled(changes)
    return head + [f"segment {seg}: {text}" for seg, _, _, _, text in changes]


def _ratio(change: Change) -> str | None:
    """The factor a length or radius changed by, as printed; None for other changes."""
    _, attr, old, new, _ = change
    if attr not in DIMENSIONS or not old:
        return None
    return num(new / old)  # type: ignore[operator]


def _scaled(changes: list[Change]) -> tuple[list[str], list[Change]]:
    """Fold the lengths and radii that all changed by one factor (a new stature) into one line."""
    counts = Counter(r for c in changes if (r := _ratio(c)) is not None)
    if not counts or counts.most_common(1)[0][1] < MIN_SCALED:
        return [], changes
    factor, count = counts.most_common(1)[0]
    return ([f"{count} segment lengths and radii scaled x{factor}"],
            [c for c in changes if _ratio(c) != factor])
