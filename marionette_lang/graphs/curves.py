"""The data of `marionette plot`: a figure's segment angles over a scene's frames, exactly as the
runtime samples them, with its keys, limits and the spans its motion sources rule."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Clip, Figure, Motion, Scene
from marionette_lang.runtime.inbetween import sample_figure

AXES = ("x", "y", "z")


@dataclass(frozen=True)
class SourceSpan:
    """The scene frames first..last a motion source rules, and what it is called."""

    first: int
    last: int
    label: str
    keys: tuple[float, ...]  # scene frames of its keys (a script's), within first..last


@dataclass(frozen=True)
class AngleCurves:
    """A figure's angles, in degrees: `angles[f, s, a]` is segment `segments[s]`'s angle about
    axis AXES[a] at scene frame `frames[f]`."""

    scene: str
    figure: str
    frames: np.ndarray  # (F,) scene frames
    segments: tuple[str, ...]
    angles: np.ndarray  # (F, S, 3) degrees
    limits: tuple[tuple[tuple[float, float] | None, ...], ...]  # per segment, per axis, degrees
    spans: tuple[SourceSpan, ...]


def source_label(motion: Motion) -> str:
    if isinstance(motion, Clip):
        return f"script {motion.script}"
    return "walk" if motion.source == "walk" else f"take {motion.label}"


def source_spans(figure: Figure, first: int, last: int) -> tuple[SourceSpan, ...]:
    """Each source rules from its start until the next starts (the first holds before its start)."""
    clips = figure.clips
    spans: list[SourceSpan] = []
    for n, clip in enumerate(clips):
        begin = first if n == 0 else max(first, clip.start)
        end = last if n + 1 == len(clips) else min(last, clips[n + 1].start - 1)
        if begin > end:
            continue
        keys: tuple[float, ...] = ()
        if isinstance(clip, Clip):
            keys = tuple(k for k in (clip.start + kf / clip.rate for kf in clip.key_frames) if begin <= k <= end)
        spans.append(SourceSpan(begin, end, source_label(clip), keys))
    return tuple(spans)


def moving_segments(angles: np.ndarray, names: tuple[str, ...]) -> tuple[str, ...]:
    """The segments whose angles change over the frames (radians or degrees, (F, S, 3))."""
    moves = np.ptp(angles, axis=0).max(axis=1) > 1e-12 if len(angles) else np.zeros(len(names), bool)
    return tuple(n for n, m in zip(names, moves, strict=True) if m)


def angle_curves(scene: Scene, figure: Figure, segments: tuple[str, ...] | None = None) -> AngleCurves:
    """The figure's angles over all the scene's frames; `segments` picks (and orders) segments,
    default those that move (all of them when none does)."""
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    radians, _ = sample_figure(figure, frames)
    names = tuple(s.name for s in figure.body.segments)
    if segments is None:
        segments = moving_segments(radians, names) or names
    index = [names.index(s) for s in segments]
    body = figure.body.segments
    limits = tuple(tuple(None if r is None else (math.degrees(r[0]), math.degrees(r[1])) for r in body[i].limits)
                   for i in index)
    return AngleCurves(scene.name, figure.name, frames, segments, np.degrees(radians[:, index, :]), limits,
                       source_spans(figure, scene.start, scene.end))
