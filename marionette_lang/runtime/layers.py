"""A figure's motion sources layered (issue 16; the rules are docs/motion.md's "Layers").

The sources are layers, bottom first in the order of `Figure.clips` (by start, then as written).
Each drives its `Layer.segments` from the frame it becomes active (its start; the scene's first
frame for the sources that start first) to the end of the scene, holding its last frame after it
ends. Over what is below it a layer replaces its segments' rotations, or with `add` post-multiplies
its rotation relative to the rest pose (R = R_below R_rest^-1 R_source), mixed in by the fraction
`weight * min(1, (f - start) / blend)`: slerp for segments that turn about every axis, per angle
for those whose limits fix an axis (as `interpolate slerp` does). Everything here is vectorised
over frames and segments; Python loops run over the figure's sources only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from marionette_lang.core.ir import Figure, Layer, Motion
from marionette_lang.runtime.curves import fixed_axes, nearest, quaternion_matrices, slerp
from marionette_lang.runtime.rotations import euler_quaternions, matrix_euler, quaternion_product

NEVER = np.inf  # a segment no later layer covers
Sampler = Callable[[Motion, np.ndarray], tuple[np.ndarray, np.ndarray]]  # one source at scene frames


def driven(layer: Layer, count: int) -> np.ndarray:
    """(S,) whether the layer drives each of a body's `count` segments."""
    mask = np.zeros(count, dtype=bool)
    mask[list(range(count)) if layer.segments is None else list(layer.segments)] = True
    return mask


def active_from(clips: tuple[Motion, ...]) -> np.ndarray:
    """(C,) the first scene frame each source drives: its start, or -inf for those that start first
    (they hold their first frame from the scene's first frame on, as a figure's first play does)."""
    starts = np.array([c.start for c in clips], dtype=np.float64)
    return np.where(starts == starts.min(), -np.inf, starts) if len(starts) else starts


def full_from(clip: Motion, first: float) -> float:
    """The first frame from which a layer wholly replaces what is below it on its segments; never
    for an `add` layer or one of weight below 1."""
    layer = clip.layer
    if layer.add or layer.weight < 1.0:
        return NEVER
    return max(first, float(clip.start + layer.blend)) if layer.blend else first


def covers(figure: Figure) -> np.ndarray:
    """(C, S) for each source and segment, the first scene frame from which a later source wholly
    hides it there (inf: never). Source i is visible on segment s at frame f while f < covers[i, s]."""
    clips, count = figure.clips, len(figure.body.segments)
    out = np.full((len(clips), count), NEVER)
    starts = active_from(clips)
    cover = np.full(count, NEVER)
    for i in range(len(clips) - 1, -1, -1):  # top down: each source is hidden by those above it
        out[i] = cover
        cover = np.where(driven(clips[i].layer, count), np.minimum(cover, full_from(clips[i], starts[i])), cover)
    return out


def fractions(clip: Motion, first: float, frames: np.ndarray) -> np.ndarray:
    """(F,) how much of the source is mixed in at each frame: 0 before it is active, then
    weight x min(1, (f - start) / blend)."""
    layer = clip.layer
    ramp = np.clip((frames - clip.start) / layer.blend, 0.0, 1.0) if layer.blend else np.ones(len(frames))
    return np.where(frames >= first, layer.weight * ramp, 0.0)


def mix(below: np.ndarray, source: np.ndarray, rest: np.ndarray, u: np.ndarray, add: bool,
        free: np.ndarray) -> np.ndarray:
    """(F, K, 3) angles of K segments: `source` mixed over `below` by fractions u (F,).

    Free segments (turning about every axis) as rotations: slerp from below toward the source's
    rotation, or for `add` toward R_below R_rest^-1 R_source. The others per angle:
    below + u (source - below), or for `add` below + u (source - rest). A free segment's angles are
    those of its rotation nearest the per-angle result, so they run on continuously."""
    w = u[:, None, None]
    out = below + w * (source - (rest if add else below))
    if free.any():
        qb = euler_quaternions(below[:, free])
        qs = euler_quaternions(source[:, free])
        if add:
            inverse_rest = euler_quaternions(rest[free]) * np.array([-1.0, -1.0, -1.0, 1.0])
            qs = quaternion_product(qb, quaternion_product(inverse_rest, qs))
        qs = qs * np.where(np.sum(qb * qs, axis=-1, keepdims=True) < 0, -1.0, 1.0)  # the shorter arc
        turned = matrix_euler(quaternion_matrices(slerp(qb, qs, w)))
        out[:, free] = nearest(turned, out[:, free])
    return out


def compose(figure: Figure, frames: np.ndarray, sample: Sampler) -> tuple[np.ndarray, np.ndarray]:
    """Scene frames (F,) -> (F, S, 3) angles and (F, 3) root translations of the layered sources.

    `sample(clip, frames)` gives one source's (n, S, 3) angles and (n, 3) root translations at
    scene frames; each source is sampled only on the frames where some segment of it shows. The
    lowest source, when plain, gives every segment (its undriven ones are at rest), so a figure
    of one plain source is that source exactly."""
    body = figure.body
    count = len(body.segments)
    rest = np.array([s.rest for s in body.segments], dtype=np.float64)
    rest_at = np.asarray(body.root_at, dtype=np.float64)
    angles = np.broadcast_to(rest, (len(frames), count, 3)).copy()
    roots = np.broadcast_to(rest_at, (len(frames), 3)).copy()
    free = ~fixed_axes(body)
    starts, hidden = active_from(figure.clips), covers(figure)
    for i, clip in enumerate(figure.clips):
        mask = driven(clip.layer, count)
        moves_root = bool(mask[0])  # the root's translation goes with the root segment
        if i == 0 and clip.layer.plain:
            mask[:] = True  # the segments it does not drive are at rest in it
        until = hidden[i][mask].max(initial=-np.inf)
        rows = np.flatnonzero((frames >= starts[i]) & (frames < until))
        if not len(rows):
            continue
        a, r = sample(clip, frames[rows])
        u = fractions(clip, starts[i], frames[rows])
        cols = np.flatnonzero(mask)
        if clip.layer.plain:
            angles[np.ix_(rows, cols)] = a[:, cols]
            if moves_root:
                roots[rows] = r
            continue
        angles[np.ix_(rows, cols)] = mix(angles[np.ix_(rows, cols)], a[:, cols], rest[cols], u, clip.layer.add,
                                         free[cols])
        if moves_root:
            w = u[:, None]
            roots[rows] += w * (r - (rest_at if clip.layer.add else roots[rows]))
    return angles, roots

