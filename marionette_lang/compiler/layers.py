"""Layers (issue 16): the options after a figure's source, and what the layering says about a figure.

`play fix from 0 add weight 0.5 blend 10`: `add`, `weight W` (a plain factor, 0..1) and
`blend N` (a frame count) may follow any `play`, `walk` or `take`, in any order, each once. The
segments a source drives come with it (compiler.scripts, compiler.motion, compiler.walk_options,
compiler.tracked_take); the rules are docs/motion.md's "Layers" and the runtime's runtime.layers.
Once the scene's frames are known, a source that no frame shows is W160, located at it with a note
at the source that hides it; a script that drives nothing is W161; frames that mixing takes outside
a joint's limits are E163 (W163 under --clamp, and the runtime holds them).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from lark import Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.syntax import span, subtrees
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import AXES, Clip, Figure, Motion
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.inbetween import layered
from marionette_lang.runtime.layers import active_from, covers, driven, full_from

OPTIONS = ("layer_add", "layer_weight", "layer_blend")
WORD = {"layer_add": "add", "layer_weight": "weight", "layer_blend": "blend"}
CHUNK = 4096  # scene frames composed at once by `check_limits`


def with_layer(diags: Diagnostics, path: str, part: Tree, source: Motion) -> Motion | None:
    """The source with the layer options written after it; None after reporting a bad one."""
    options = [t for t in subtrees(part) if t.data in OPTIONS]
    if not options:
        return source
    seen: dict[str, Span] = {}
    add, weight, blend, ok = False, 1.0, 0, True
    for item in options:
        where = span(path, item)
        if item.data in seen:
            diags.error("E031", f"`{WORD[item.data]}` is written twice for {source.name} (first at column "
                        f"{seen[item.data].col})", where, "keep one: the file should say what it means once")
            ok = False
            continue
        seen[item.data] = where
        if item.data == "layer_add":
            add = True
            continue
        tok = item.children[0]
        kind = units.FACTOR if item.data == "layer_weight" else units.COUNT
        value = units.token_quantity(path, tok, kind, diags)  # type: ignore[arg-type]
        if value is None:
            ok = False
        elif item.data == "layer_weight" and not 0.0 <= value <= 1.0:
            diags.error("E162", f"weight {tok} of {source.name} is outside 0..1", span(path, tok),
                        "a weight mixes the source in: 0 shows what is below, 1 the source alone")
            ok = False
        elif item.data == "layer_weight":
            weight = value
        elif value < 0:
            diags.error("E023", "a blend cannot be negative", span(path, tok),
                        "`blend N` crossfades the source in over the N frames from its start")
            ok = False
        else:
            blend = int(value)
    if not ok:
        return None
    first, last = span(path, options[0]), span(path, options[-1])
    where = Span(path, first.line, first.col, last.end_line, last.end_col)
    return replace(source, layer=replace(source.layer, add=add, weight=weight, blend=blend, span=where))


def check_layers(diags: Diagnostics, scene: str, figure: Figure, first: int, last: int) -> None:
    """W161 for a script that drives no segment; W160 for a source wholly hidden on the scene's
    frames first..last, located at it, with a note at each source that hides it."""
    clips = figure.clips
    count = len(figure.body.segments)
    starts, hidden = active_from(clips), covers(figure)
    drives = np.array([driven(c.layer, count) for c in clips]).reshape(len(clips), count)
    full = np.array([full_from(c, starts[j]) for j, c in enumerate(clips)])
    for i, clip in enumerate(clips):
        mask = drives[i]
        if not mask.any():
            if isinstance(clip, Clip):
                diags.warning("W161", f"script `{clip.script}` drives no segment of figure `{figure.name}`: its keys "
                              "are `rest` and it has no tracks, so playing it changes nothing", clip.span,
                              "a script drives the segments its keys' poses and its tracks name; to take segments "
                              "back to rest, key a pose that names them")
            continue
        shown_from = max(float(first), starts[i])
        if shown_from > last or hidden[i][mask].max() > shown_from:
            continue  # it starts after the scene's frames (nothing hides it), or some segment of it shows
        # For each segment it drives, the first source above it that covers it from where it is hidden.
        above = drives[i + 1:] & (full[i + 1:, None] == hidden[i][None])
        hiders = [clips[i + 1 + int(j)] for j in dict.fromkeys(np.argmax(above[:, mask], axis=0).tolist())]
        names = " and ".join(h.name for h in hiders)
        verb = "drives" if len(hiders) == 1 else "drive"
        diags.warning("W160", f"{clip.name} is wholly hidden on figure `{figure.name}` in scene `{scene}`: "
                      f"{names} {verb} every segment it drives from its first frame on",
                      clip.span, "give a later source `add` or a `weight` below 1, start it later, or "
                      "remove the hidden one", related=tuple((h.span, f"{h.name} hides it here") for h in hiders))


def check_limits(diags: Diagnostics, clamp: bool, scene: str, figure: Figure, first: int, last: int) -> None:
    """Frames where layers mix (an `add`, a weight, a blend) are held to the limits and locks as
    every generated frame is: the first that leaves them is E163, or W163 under --clamp."""
    if all(c.layer.plain for c in figure.clips):
        return  # each segment is one source's, and each source has been checked
    body = figure.body
    found: tuple[int, int, int, float, float] | None = None  # frame, segment, axis (-1: lock), value, cond
    count = 0
    for a in range(first, last + 1, CHUNK):
        frames = np.arange(a, min(last, a + CHUNK - 1) + 1, dtype=np.float64)
        angles = layered(figure, frames)[0]  # before the runtime holds them
        _, outside, broken = hold_limits(angles, body)
        bad = outside.any(axis=2) | broken
        count += int(bad.any(axis=1).sum())
        if found is None and bad.any():
            f, s = (int(v) for v in np.argwhere(bad)[0])
            ax = int(np.argmax(outside[f, s])) if outside[f, s].any() else -1
            found = (int(frames[f]), s, ax, float(angles[f, s, ax]), 0.0)
    if found is None:
        return
    frame, s, ax, value, _ = found
    seg = body.segments[s]
    if ax >= 0:
        lo, hi = seg.limits[ax] or (0.0, 0.0)
        detail = (f"take `{seg.name}` {AXES[ax]} to {np.degrees(value):.6g}deg at frame {frame} of scene "
                  f"`{scene}`, outside its limit {np.degrees(lo):g}deg..{np.degrees(hi):g}deg")
    else:
        lock = seg.lock
        assert lock is not None
        detail = (f"break the lock of `{seg.name}` at frame {frame} of scene `{scene}`: {AXES[lock.axis]} is "
                  f"held at 0deg unless {AXES[lock.cond_axis]} > {np.degrees(lock.threshold):g}deg")
    message = f"the layers of figure `{figure.name}` {detail}"
    where = next((c.layer.span for c in reversed(figure.clips) if not c.layer.plain), None) or figure.span
    if clamp:
        diags.warning("W163", message + f"; held at the limits on {count} frame{'s' * (count != 1)}", where)
    else:
        diags.error("E163", message, where, "pass --clamp to hold layered frames at the limits with a warning, "
                    "or lower the `add` layer's angles or its weight")

