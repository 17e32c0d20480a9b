"""Scripts compared key by key: inserted, removed, retimed (frame numbers), eases and tracks.

Keys are matched by the sequence of poses they name (difflib's longest matching runs), so
inserting a key shows as one insertion and the later keys' new frames as retimings, rather
than every key after it changing pose. Keys are numbered from 1 as they are written.
"""

from __future__ import annotations

from difflib import SequenceMatcher

from marionette_lang.core.ir import AXES
from marionette_lang.diff.snapshot import KeySnap, Point, ScriptSnap
from marionette_lang.diff.text import arrow, deg, num, same


def script_changes(a: ScriptSnap, b: ScriptSnap) -> list[str]:
    lines: list[str] = []
    if a.target != b.target:
        lines.append(f"for {arrow(a.target, b.target)}")
    if not same(a.fps, b.fps):
        lines.append(f"fps {arrow(_fps(a.fps), _fps(b.fps))}")
    if a.interpolate != b.interpolate:
        lines.append(f"interpolate {arrow(a.interpolate, b.interpolate)}")
    return lines + _keys(a.keys, b.keys) + _tracks(a, b)


def _fps(value: float | None) -> str:
    return "the scene's" if value is None else num(value)


def _keys(old: tuple[KeySnap, ...], new: tuple[KeySnap, ...]) -> list[str]:
    lines: list[str] = []
    matcher = SequenceMatcher(None, [k.pose for k in old], [k.pose for k in new], autojunk=False)
    for op, i1, i2, j1, j2 in matcher.get_opcodes():
        if op == "equal" or (op == "replace" and i2 - i1 == j2 - j1):
            for i, j in zip(range(i1, i2), range(j1, j2), strict=True):
                lines += _key_pair(i, old[i], j, new[j])
            continue
        lines += [f"key {i + 1} removed: {old[i].pose} at frame {old[i].frame}" for i in range(i1, i2)]
        lines += [f"key {j + 1} inserted: {new[j].pose} at frame {new[j].frame}" for j in range(j1, j2)]
    return lines


def _key_pair(i: int, a: KeySnap, j: int, b: KeySnap) -> list[str]:
    name = f"key {i + 1}" + (f" (now {j + 1})" if i != j else "")
    lines = [f"{name} pose {arrow(a.pose, b.pose)}"] if a.pose != b.pose else []
    if a.frame != b.frame:
        lines.append(f"{name} retimed: frame {arrow(str(a.frame), str(b.frame))}")
    if a.ease != b.ease:
        lines.append(f"{name} ease {arrow(a.ease, b.ease)}")
    return lines


def _tracks(a: ScriptSnap, b: ScriptSnap) -> list[str]:
    lines: list[str] = []
    for seg, axis in sorted(a.tracks.keys() | b.tracks.keys()):
        name = f"track {seg} {AXES[axis]}"
        old, new = a.tracks.get((seg, axis)), b.tracks.get((seg, axis))
        if old is None or new is None:
            points = new if old is None else old
            assert points is not None
            lines.append(f"{name}: {'added' if old is None else 'removed'} ({len(points)} points)")
            continue
        lines += [f"{name}: {text}" for text in _points(old, new)]
    return lines


def _points(old: tuple[Point, ...], new: tuple[Point, ...]) -> list[str]:
    """Points matched by frame: a point at a new frame is one removed and one inserted."""
    by_old = {f: (v, e) for f, v, e in old}
    by_new = {f: (v, e) for f, v, e in new}
    lines: list[str] = []
    for frame in sorted(by_old.keys() | by_new.keys()):
        at = f"point at frame {num(frame)}"
        if frame not in by_new:
            lines.append(f"{at} removed ({deg(by_old[frame][0])})")
        elif frame not in by_old:
            lines.append(f"{at} inserted ({deg(by_new[frame][0])})")
        else:
            (v0, e0), (v1, e1) = by_old[frame], by_new[frame]
            if not same(v0, v1):
                lines.append(f"{at}: {arrow(deg(v0), deg(v1))}")
            if e0 != e1:
                lines.append(f"{at}: ease {arrow(e0, e1)}")
    return lines
