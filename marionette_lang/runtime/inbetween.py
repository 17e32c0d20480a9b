"""Sampling scripts at scene frames: the thesis's linear inbetweening, and issue 4's curves.

Each angle and the root translation are interpolated separately between keys (linearly
by default; `runtime.curves` has the eases, splines and slerp); a script holds its first
key before it starts and its last key after it ends; with several plays, each rules from
its start until the next one starts. Generated frames are held to the body's limits.
"""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import Clip, Figure, Motion, Samples
from marionette_lang.runtime.curves import bspline, ease_codes, fixed_axes, hold_limits, slerp_angles, spline, warp
from marionette_lang.runtime.layers import compose
from marionette_lang.runtime.skeleton import rest_angles


def key_arrays(clip: Clip) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K,) key frames, (K, S, 3) angles and (K, 3) root translations of a clip."""
    frames = np.asarray(clip.key_frames, dtype=np.float64)
    angles = np.array([k.angles for k in clip.keys], dtype=np.float64)
    roots = np.array([k.root_at for k in clip.keys], dtype=np.float64)
    return frames, angles, roots


def linear(key_frames: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise-linear samples of `values` (K, ...) at times `t` (F,), held outside the keys."""
    if len(key_frames) == 1:
        return np.broadcast_to(values[0], t.shape + values.shape[1:]).copy()
    i = np.clip(np.searchsorted(key_frames, t, side="right") - 1, 0, len(key_frames) - 2)
    span = key_frames[i + 1] - key_frames[i]
    frac = np.clip((t - key_frames[i]) / np.where(span > 0, span, 1.0), 0.0, 1.0)
    frac = frac.reshape(frac.shape + (1,) * (values.ndim - 1))
    return values[i] + frac * (values[i + 1] - values[i])


def sample_figure(figure: Figure, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scene frames (F,) -> (F, S, 3) segment angles and (F, 3) root translations: the figure's
    sources layered (runtime.layers), held to the body's limits where layers mix."""
    angles, roots = layered(figure, frames)
    if all(c.layer.plain for c in figure.clips):
        return angles, roots  # each segment is one source's, already within the limits
    return hold_limits(angles, figure.body)[0], roots


def layered(figure: Figure, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The figure's sources at scene frames, layered, before mixed frames are held to the limits
    (the compiler checks exactly these); a figure without sources holds its rest pose."""
    body = figure.body
    if not figure.clips:
        angles = rest_angles(body)
        return (np.broadcast_to(angles, (len(frames), *angles.shape)).copy(),
                np.broadcast_to(np.asarray(body.root_at, dtype=np.float64), (len(frames), 3)).copy())
    per_angle = fixed_axes(body)

    def sample(clip: Motion, at: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = (at - clip.start) * clip.rate
        if isinstance(clip, Samples):
            return sample_samples(clip, t)
        clip_angles, roots = sample_clip(clip, t, per_angle)
        return hold_limits(clip_angles, body)[0], roots

    return compose(figure, frames, sample)


CURVES = {"linear": linear, "spline": spline, "bspline": bspline, "slerp": linear}


def sample_clip(clip: Clip, t: np.ndarray, per_angle: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A script at script times `t` (F,) -> (F, S, 3) angles and (F, 3) root translations, before
    limits are held: the compiler checks exactly these values.

    Eases warp time inside their intervals; slerp turns orientations along the shorter arc while
    the root translation, the tracks' angles and the segments marked `per_angle` (see
    `fixed_axes`) stay linear; tracks then replace their axes.
    """
    key_frames, key_angles, key_roots = key_arrays(clip)
    codes = ease_codes(clip.eases, len(key_frames))
    if clip.interpolate == "linear" and codes is None and not clip.tracks:
        return linear(key_frames, key_angles, t), linear(key_frames, key_roots, t)  # the thesis's, exactly
    curve = CURVES[clip.interpolate]
    warped = warp(key_frames, codes, t)
    angles = (slerp_angles if clip.interpolate == "slerp" else curve)(key_frames, key_angles, warped)
    if clip.interpolate == "slerp" and per_angle is not None and per_angle.any():
        angles[:, per_angle] = linear(key_frames, key_angles[:, per_angle], warped)
    roots = curve(key_frames, key_roots, warped)
    for track in clip.tracks:
        times = np.asarray(track.frames, dtype=np.float64)
        along = warp(times, ease_codes(track.eases, len(times)), t)
        angles[:, track.segment, track.axis] = curve(times, np.asarray(track.values, dtype=np.float64), along)
    return angles, roots


def sample_samples(source: Samples, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A take or walk at sample times `t`: linear between samples (resampling a take recorded at
    another rate), held before the first sample and after the last."""
    index = np.arange(len(source.angles), dtype=np.float64)
    return linear(index, source.angles, t), linear(index, source.root_at, t)
