"""Budgets: what a scene will cost, estimated from its declared sizes before anything is built.

One estimate a resource, each from sizes the source declares (frames, joints, points, names), so
a scene that would outrun memory is refused in time proportional to its text, not to its frames:
the frames its plays span (`frames`, or the end of the longest play at the ratio of rates), the
runtime arrays (frames x joints), the clouds (points over all figures), the USD joint paths
(every joint names its whole ancestry, so a deep chain costs depth squared) and the written file. docs/budgets.md
gives the rules; compile, render, export and the language server all compile through
`compile_file`, so they share them, and `usd.geometry.bake_fits` adds `--bake`'s points here.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable

from marionette_lang.core.ir import Body, Motion, Scene

DEFAULT_MEMORY_BUDGET = 2 * 1024**3
# Peak runtime bytes per joint and frame: local and world 4x4 float64 matrices,
# angles, quaternions and the float32 copies handed to USD.
BYTES_PER_JOINT_FRAME = 400
# Peak bytes per character of USD joint paths: the path strings, their tokens in the skeleton's
# and the animation's joint lists, and the layer's copies (a 20,000-deep chain of 1.4e9 path
# characters peaked at 5.5 GB).
BYTES_PER_PATH_CHAR = 4
# Bytes per point and frame that `--bake` may hold at its peak: float32 points and normals in the
# layer (24), the saved file's copy, and the self-check's read-back. Measured peaks (100,000 points
# x 90 frames) were about 37 bytes for .usdc and 100 for .usda, whose text writer holds more.
BAKE_BYTES_PER_POINT_FRAME = 144
# Peak bytes per cloud point while its prim is sampled, skinned and written (measured: about 260
# for .usdc, 480 for .usda; the compiler does not know the format, so it counts the binary one and
# `output_bytes` the file).
CLOUD_BYTES_PER_POINT = 260
# The written file, per unit, as upper bounds over the examples (.usdc; .usda is text, about four
# times as large): a joint and time sample holds a quatf rotation, a float3 translation and a
# half3 scale (34 bytes) with the crate's index, and for the segment's cloud and stick prims (issue
# 15) a float3 translate and a quatd orient each (88 bytes); a joint, once, its rest and bind matrices (two
# matrix4d) and its stick's points (100,000 flat segments wrote 375 bytes a joint); a cloud point
# its position, width, joint indices and weights; each path character is written twice (the
# skeleton's and the animation's joints).
FILE_BYTES = {"joint_frame": 128, "joint": 400, "point": 48, "bake_point_frame": 24, "path_char": 2,
              "fixed": 64 * 1024}
TEXT_FACTOR = 4


def memory_budget_from_env() -> int:
    value = os.environ.get("MARIONETTE_MEMORY_BUDGET")
    return int(value) if value and value.isdigit() else DEFAULT_MEMORY_BUDGET


def size(n: int) -> str:
    """A byte count for people: `2 GiB`, `1005.83 GiB`, `97.66 KiB`, `512 bytes`."""
    for unit, scale in (("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if abs(n) >= scale:
            return f"{n / scale:.2f}".rstrip("0").rstrip(".") + f" {unit}"
    return f"{n} bytes"


# -- frames -------------------------------------------------------------------------------------
def motion_end(clip: Motion) -> float:
    """The scene frame a play, walk or take ends on: its start plus its length at its rate."""
    return clip.start + clip.length / clip.rate


def frame_span(frames: tuple[int, int] | None, clips: Iterable[Motion]) -> tuple[int, int]:
    """The scene's frames: `frames A..B` if it says so, else 0 to the end of its longest play."""
    if frames is not None:
        return frames
    return 0, math.ceil(max((motion_end(c) for c in clips), default=0.0))


def frame_count(frames: tuple[int, int]) -> int:
    return frames[1] - frames[0] + 1


# -- joints and the runtime arrays ---------------------------------------------------------------
def joint_count(body: Body) -> int:
    """Segments plus one end joint per leaf (SPEC section 6)."""
    parents = {s.parent for s in body.segments}
    return len(body.segments) + sum(1 for i in range(len(body.segments)) if i not in parents)


def runtime_bytes(frames: int, bodies: Iterable[Body]) -> int:
    """Frames x joints x BYTES_PER_JOINT_FRAME: the arrays the runtime poses every frame in."""
    return frames * sum(joint_count(b) for b in bodies) * BYTES_PER_JOINT_FRAME


def scene_bytes(scene: Scene) -> int:
    return runtime_bytes(scene.frame_count, (f.body for f in scene.figures))


# -- clouds --------------------------------------------------------------------------------------
def cloud_points(points: Iterable[int]) -> int:
    """Points over all of a scene's figures: every figure's cloud is sampled and written, drawn or not."""
    return sum(points)


def bake_points(scene: Scene) -> int:
    """An upper bound on the points `--bake` poses at each frame: every cloud, and two ends per segment."""
    return sum(f.styles.cloud.points + 2 * len(f.body.segments) for f in scene.figures)


def bake_bytes(scene: Scene) -> int:
    """What `--bake` needs for the per-frame points of the scene's clouds and sticks."""
    return bake_points(scene) * scene.frame_count * BAKE_BYTES_PER_POINT_FRAME


def cloud_bytes(points: int) -> int:
    """What sampling and writing `points` cloud points (over all figures) may hold at its peak."""
    return points * CLOUD_BYTES_PER_POINT


# -- the written file ----------------------------------------------------------------------------
def output_bytes(scene: Scene, text: bool, bake: bool) -> int:
    """An upper bound on the size of the USD file `compile` writes for `scene`: its joints' time
    samples, its clouds, its joint paths, and with `bake` the per-frame points. Checked against
    the free space of the output's disk before any work, so a full disk is refused at once and
    not found by a half-written temporary file."""
    joints = sum(joint_count(f.body) for f in scene.figures)
    points = sum(f.styles.cloud.points for f in scene.figures)
    n = (scene.frame_count * joints * FILE_BYTES["joint_frame"] + joints * FILE_BYTES["joint"]
         + points * FILE_BYTES["point"]
         + sum(path_chars(f.body) for f in scene.figures) * FILE_BYTES["path_char"] + FILE_BYTES["fixed"])
    if bake:
        n += scene.frame_count * bake_points(scene) * FILE_BYTES["bake_point_frame"]
    return n * (TEXT_FACTOR if text else 1)


# -- joint paths ---------------------------------------------------------------------------------
def path_chars(body: Body) -> int:
    """Characters of a body's USD joint paths (`root/spine/neck`, and `.../hand_end` at each leaf),
    summed in one pass over the segments, whose parents come first: no path is built."""
    names = [len(seg.name) for seg in body.segments]
    length: list[int] = []
    grow = length.append
    for seg, own in zip(body.segments, names, strict=True):
        parent = seg.parent
        grow(own + length[parent] + 1 if parent >= 0 else own)
    parents = {seg.parent for seg in body.segments}
    # each leaf's end joint: its path, a slash, its name and `_end`
    ends = sum(length[i] + names[i] + 5 for i in range(len(names)) if i not in parents)
    return sum(length) + ends


def path_bytes(bodies: Iterable[Body]) -> int:
    return sum(path_chars(b) for b in bodies) * BYTES_PER_PATH_CHAR
