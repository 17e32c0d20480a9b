"""Scenes and trackers compared: frames, fps, figures (body, placement, motion sources, styles),
cameras; a tracker's class, rig, rate, filter, LED groups and derived points.

What a figure plays is compared by its description (`play wave from 0`), and a source found in
both versions by how it is layered (`add`, `weight`, `blend`); what the script itself does is
the script's lines. A walk or take whose samples changed while its
description did not (a walk option, a re-recorded take) is one line.
"""

from __future__ import annotations

from dataclasses import fields
from difflib import SequenceMatcher

import numpy as np

from marionette_lang.core.ir import Body, Camera, Clip, Figure, Motion, Scene, Styles, Tracker
from marionette_lang.diff.bodies import close
from marionette_lang.diff.text import arrow, deg, num, vec


def scene_changes(a: Scene, b: Scene) -> list[str]:
    lines: list[str] = []
    if a.fps != b.fps:
        lines.append(f"fps {arrow(num(a.fps), num(b.fps))}")
    if (a.start, a.end) != (b.start, b.end):
        lines.append(f"frames {arrow(f'{a.start}..{a.end}', f'{b.start}..{b.end}')}")
    figs_a, figs_b = {f.name: f for f in a.figures}, {f.name: f for f in b.figures}
    for name in sorted(figs_a.keys() | figs_b.keys()):
        fa, fb = figs_a.get(name), figs_b.get(name)
        if fa is None or fb is None:
            fig = fb if fa is None else fa
            assert fig is not None
            lines.append(f"figure {name}: {'added' if fa is None else 'removed'} ({fig.body.name})")
        else:
            lines += [f"figure {name}: {text}" for text in _figure(fa, fb)]
    cams_a, cams_b = {c.name: c for c in a.cameras}, {c.name: c for c in b.cameras}
    for name in sorted(cams_a.keys() | cams_b.keys()):
        ca, cb = cams_a.get(name), cams_b.get(name)
        if ca is None or cb is None:
            lines.append(f"camera {name}: {'added' if ca is None else 'removed'}")
        else:
            lines += [f"camera {name}: {text}" for text in _camera(ca, cb)]
    return lines


def _figure(a: Figure, b: Figure) -> list[str]:
    lines = [f"body {arrow(a.body.name, b.body.name)}"] if a.body.name != b.body.name else []
    if not close(a.at, b.at):
        lines.append(f"at {arrow(vec(a.at), vec(b.at))}")
    if not close(a.facing, b.facing):
        lines.append(f"facing {arrow(deg(a.facing), deg(b.facing))}")
    return lines + _motion(a.clips, b.clips) + _styles(a.styles, b.styles)


def describe(source: Motion, layer: bool = True) -> str:
    """A motion source as it is written in the figure, with its layer options unless `layer` is False."""
    if isinstance(source, Clip):
        text = f"play {source.script} from {source.start}"
    elif source.source == "walk":
        text = f"walk from {source.start}"
    else:
        text = f'take "{source.label}" from {source.start}'
    options = source.layer.describe() if layer else ""
    return f"{text} {options}" if options else text


def _motion(old: tuple[Motion, ...], new: tuple[Motion, ...]) -> list[str]:
    """Sources are matched by what they play and when (`play fix from 0`); a matched source whose
    layer changed says how (`add`, `weight`, `blend`), as does one whose samples changed."""
    lines: list[str] = []
    da, db = [describe(c, False) for c in old], [describe(c, False) for c in new]
    for op, i1, i2, j1, j2 in SequenceMatcher(None, da, db, autojunk=False).get_opcodes():
        if op == "equal":
            for i, j in zip(range(i1, i2), range(j1, j2), strict=True):
                lines += [f"{da[i]}: {text}" for text in layer_changes(old[i], new[j])]
                if not _same_samples(old[i], new[j]):
                    lines.append(f"{da[i]}: samples changed")
        elif op == "replace" and i2 - i1 == j2 - j1:
            lines += [f"motion {arrow(describe(old[i]), describe(new[j]))}"
                      for i, j in zip(range(i1, i2), range(j1, j2), strict=True)]
        else:
            lines += [f"motion removed: {describe(old[i])}" for i in range(i1, i2)]
            lines += [f"motion added: {describe(new[j])}" for j in range(j1, j2)]
    return lines


def layer_changes(a: Motion, b: Motion) -> list[str]:
    """How one source's layering changed: `add` on or off, its weight, its blend."""
    la, lb = a.layer, b.layer
    mode = {False: "replace", True: "add"}
    lines = [f"layer {arrow(mode[la.add], mode[lb.add])}"] if la.add != lb.add else []
    if la.weight != lb.weight:
        lines.append(f"weight {arrow(num(la.weight), num(lb.weight))}")
    if la.blend != lb.blend:
        lines.append(f"blend {arrow(str(la.blend), str(lb.blend))}")
    return lines


def _same_samples(a: Motion, b: Motion) -> bool:
    if isinstance(a, Clip) or isinstance(b, Clip):
        return True  # a script's changes are the script's lines
    return (a.rate == b.rate and a.angles.shape == b.angles.shape and np.allclose(a.angles, b.angles, 0, 1e-12)
            and np.allclose(a.root_at, b.root_at, 0, 1e-12))


def _styles(a: Styles, b: Styles) -> list[str]:
    lines = [f"style default {arrow(a.default, b.default)}"] if a.default != b.default else []
    for kind in ("cloud", "stick"):
        sa, sb = getattr(a, kind), getattr(b, kind)
        for f in fields(sa):
            va, vb = getattr(sa, f.name), getattr(sb, f.name)
            if not close(va, vb):
                lines.append(f"style {kind} {f.name} {arrow(_style_value(va), _style_value(vb))}")
    return lines


def _style_value(value: object) -> str:
    if value is None:  # a stick colour not given: the cloud's bone colour
        return "bone"
    if isinstance(value, tuple):
        return " ".join(num(v) for v in value)
    return str(value).lower() if isinstance(value, bool) else num(value) if isinstance(value, float) else str(value)


def _camera(a: Camera, b: Camera) -> list[str]:
    lines: list[str] = []
    for name in ("eye", "target"):
        if not close(getattr(a, name), getattr(b, name)):
            lines.append(f"{name} {arrow(vec(getattr(a, name)), vec(getattr(b, name)))}")
    if not close((a.near, a.far, a.size), (b.near, b.far, b.size)):
        lines.append(f"viewbox {arrow(vec((a.near, a.far, a.size)), vec((b.near, b.far, b.size)))}")
    return lines


def tracker_changes(a: Tracker, b: Tracker, old: dict[str, Body], new: dict[str, Body]) -> list[str]:
    lines: list[str] = []
    for name, show in (("class_name", str), ("calibration", str), ("rate", _hz), ("lowpass", _hz)):
        va, vb = getattr(a, name), getattr(b, name)
        if not close(va, vb):
            word = {"class_name": "for", "lowpass": "filter lowpass"}.get(name, name)
            lines.append(f"{word} {arrow(show(va), show(vb))}")
    if a.id_range != b.id_range:  # the garment's block of LED ids (issue 16)
        lines.append(f"ids {arrow(_block(a.id_range), _block(b.id_range))}")
    pairs = (("led", _leds(a, old), _leds(b, new)), ("derive", _derived(a, old), _derived(b, new)))
    for kind, items_a, items_b in pairs:
        lines += [f"{kind} {item}: removed" for item in sorted(items_a - items_b)]
        lines += [f"{kind} {item}: added" for item in sorted(items_b - items_a)]
    return lines


def _block(ids: tuple[int, int] | None) -> str:
    return "none" if ids is None else f"{ids[0]}..{ids[1]}"


def _hz(value: float | None) -> str:
    return "none" if value is None else f"{num(value)}Hz"


def _names(tracker: Tracker, bodies: dict[str, Body]) -> tuple[str, ...]:
    body = bodies.get(tracker.class_name)
    return body.names if body is not None else ()


def _leds(tracker: Tracker, bodies: dict[str, Body]) -> set[str]:
    names = _names(tracker, bodies)
    return {f"{' '.join(map(str, g.ids))} -> {names[g.segment]}" for g in tracker.groups}


def _derived(tracker: Tracker, bodies: dict[str, Body]) -> set[str]:
    names = _names(tracker, bodies)
    return {f"{names[d.segment]} = {d.function}({', '.join(names[i] for i in d.args)})" for d in tracker.derived}

