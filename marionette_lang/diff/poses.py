"""Poses compared per segment and axis, in degrees, on the values they resolve to.

Only the axes a pose sets (itself or through a base, in either version) are compared: the
others hold the class's rest angle, whose change is reported once, under the class. A change
a pose only inherits from its unchanged-named base is reported once too, under the base.
"""

from __future__ import annotations

from marionette_lang.core.ir import AXES
from marionette_lang.diff.snapshot import PoseSnap
from marionette_lang.diff.text import arrow, deg, same, same_vec, vec


def pose_changes(a: PoseSnap, b: PoseSnap, old: dict[str, PoseSnap], new: dict[str, PoseSnap]) -> list[str]:
    lines = [f"for {arrow(a.target, b.target)}"] if a.target != b.target else []
    if a.base != b.base:
        lines.append(f"base {arrow(a.base or 'none', b.base or 'none')}")
    base_a, base_b = (old.get(a.base), new.get(b.base)) if a.base == b.base and a.base else (None, None)
    for key in sorted(a.named | b.named):
        was, now = a.values.get(key), b.values.get(key)
        if same(was, now):
            continue
        if (base_a is not None and base_b is not None and key not in a.own | b.own
                and same(was, base_a.values.get(key)) and same(now, base_b.values.get(key))):
            continue  # the base's change
        lines.append(f"{key[0]} {AXES[key[1]]} {arrow(_angle(was), _angle(now))}")
    if not same_vec(a.root_at, b.root_at):
        lines.append(f"root at {arrow(_at(a.root_at), _at(b.root_at))}")
    return lines


def _angle(value: float | None) -> str:
    return "absent" if value is None else deg(value)


def _at(value: tuple[float, float, float] | None) -> str:
    return "unset" if value is None else vec(value)
