"""A check of the written file before it is renamed into place.

The USD validators do not compare array sizes with the joint list or count time
samples, so a writer bug could slip through them; this reads the file back.
"""

from __future__ import annotations

from pathlib import Path

from pxr import Sdf

from marionette_lang.core.ir import Scene
from marionette_lang.usd.arrays import FigureArrays
from marionette_lang.usd.geometry import JOINT_PRIMVAR, XFORM_OPS, expected_counts


class SelfCheckError(RuntimeError):
    """The file on disk does not hold what was meant to be written: a bug, not bad input."""


def check_layer(path: Path, scene: Scene, arrays: list[FigureArrays], bake: bool = False) -> None:
    """Every animated attribute has one sample at each frame of the scene, each with one
    element per joint, and the joint list matches the skeleton. Each figure's `Cloud`
    children hold one value per point in every per-point array (and, baked, in every frame's
    sample), all the cloud's points between them, and their transforms at every frame unless
    baked; `Sticks` holds one two-vertex curve per stick, its points sampled at every frame.

    Each attribute's samples are read in one call (its `timeSamples` field) rather than
    one query per frame: the same check of every sample, in about half the time."""
    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    if layer is None:
        raise SelfCheckError(f"cannot reopen {path}")
    frames = scene.frame_count
    expected = [float(t) for t in range(scene.start, scene.end + 1)]
    for figure, arr in zip(scene.figures, arrays, strict=True):
        size = arr.skel.size
        motion = Sdf.Path(f"/{scene.name}/{figure.name}/Skeleton/Motion")
        joints = layer.GetAttributeAtPath(motion.AppendProperty("joints"))
        if joints is None or joints.default is None or len(joints.default) != size:
            raise SelfCheckError(f"{motion}: joints do not match the skeleton")
        for name in ("translations", "rotations", "scales"):
            attr_path = motion.AppendProperty(name)
            spec = layer.GetAttributeAtPath(attr_path)
            samples = spec.GetInfo("timeSamples") if spec is not None and spec.HasInfo("timeSamples") else {}
            if sorted(samples) != expected:
                raise SelfCheckError(f"{attr_path}: {len(samples)} time samples, expected {frames} "
                                     f"(one at each frame {scene.start}..{scene.end})")
            if set(map(len, samples.values())) != {size}:
                bad = next(t for t, v in sorted(samples.items()) if len(v) != size)
                raise SelfCheckError(f"{attr_path} at {bad}: wrong number of joints")
        cloud_count, stick_count = expected_counts(figure, arr.skel)
        root = Sdf.Path(f"/{scene.name}/{figure.name}")
        cloud = _check_parts(layer, root.AppendChild("Cloud"), "Points",
                             ("normals", "widths", "primvars:displayColor", JOINT_PRIMVAR), ("points", "normals"),
                             expected, bake)
        if sum(cloud) != cloud_count:
            raise SelfCheckError(f"{root}/Cloud: {sum(cloud)} points in its children, expected {cloud_count}")
        _check_sticks(layer, root.AppendChild("Sticks"), stick_count, expected)


def _check_sticks(layer: Sdf.Layer, path: Sdf.Path, count: int, expected: list[float]) -> None:
    """One BasisCurves of `count` two-vertex curves, its points and extent sampled at every time."""
    prim = layer.GetPrimAtPath(path)
    if prim is None or prim.typeName != "BasisCurves":
        raise SelfCheckError(f"{path}: missing, or not a BasisCurves")
    counts = layer.GetAttributeAtPath(path.AppendProperty("curveVertexCounts"))
    if counts is None or counts.default is None or list(counts.default) != [2] * count:
        raise SelfCheckError(f"{path}: curveVertexCounts is not {count} curves of 2 vertices")
    if _length(layer, path.AppendProperty("points")) != 2 * count:
        raise SelfCheckError(f"{path}.points: {_length(layer, path.AppendProperty('points'))} elements, "
                             f"expected {2 * count}")
    if count:
        _samples(layer, path.AppendProperty("points"), expected, 2 * count)
        _samples(layer, path.AppendProperty("extent"), expected, 2)


def _length(layer: Sdf.Layer, path: Sdf.Path) -> int | None:
    spec = layer.GetAttributeAtPath(path)
    return None if spec is None or spec.default is None else len(spec.default)


def _samples(layer: Sdf.Layer, path: Sdf.Path, expected: list[float], want: int | None) -> None:
    """One sample at every expected time, each of `want` elements (None: a single value)."""
    spec = layer.GetAttributeAtPath(path)
    samples = spec.GetInfo("timeSamples") if spec is not None and spec.HasInfo("timeSamples") else {}
    if sorted(samples) != expected:
        raise SelfCheckError(f"{path}: {len(samples)} time samples, expected {len(expected)}")
    if want is not None and set(map(len, samples.values())) != {want}:
        bad = next(t for t, v in sorted(samples.items()) if len(v) != want)
        raise SelfCheckError(f"{path} at {bad}: {len(samples[bad])} elements, expected {want}")


def _check_parts(layer: Sdf.Layer, scope: Sdf.Path, type_name: str, per_point: tuple[str, ...],
                 animated: tuple[str, ...], expected: list[float], bake: bool) -> list[int]:
    """The points under `scope`, each child of `type_name` with one value per point in every
    per-point array and bound to no skeleton. Baked, they are `scope`'s children with every
    animated array sampled at every time; otherwise each sits in its joint's Xform of the same
    name, in a tree of Xforms moved by held xform ops (`_check_ops`). Each one's point count."""
    spec = layer.GetPrimAtPath(scope)
    if spec is None:
        raise SelfCheckError(f"{scope}: missing")
    counts: list[int] = []
    todo = list(reversed(spec.nameChildren))
    while todo:
        prim = todo.pop()
        path = prim.path
        if prim.HasInfo("apiSchemas") or any(p.name.startswith(("skel:", "primvars:skel:")) for p in prim.properties):
            raise SelfCheckError(f"{path}: bound to a skeleton (the cloud and sticks move by transforms)")
        moved = [p for p in XFORM_OPS if layer.GetAttributeAtPath(path.AppendProperty(p)) is not None]
        if not bake and prim.typeName == "Xform":
            _check_ops(layer, path, expected)
            todo.extend(reversed(prim.nameChildren))
            continue
        if prim.typeName != type_name or (not bake and prim.name != path.GetParentPath().name):
            want = f"{type_name} (baked)" if bake else f"an Xform, or the joint's own {type_name} named `{prim.name}`"
            raise SelfCheckError(f"{path}: a {prim.typeName or 'typeless prim'}, expected {want}")
        if moved:
            raise SelfCheckError(f"{path}: moved by {', '.join(moved)} (its joint's Xform moves it)")
        counts.append(_check_points(layer, path, per_point, animated, expected, bake))
    return counts


def _check_ops(layer: Sdf.Layer, path: Sdf.Path, expected: list[float]) -> None:
    """A joint's Xform: `xformOpOrder` is XFORM_OPS and each op has a default or held samples, at
    frames of the scene including its first and last (between them interpolation holds)."""
    order = layer.GetAttributeAtPath(path.AppendProperty("xformOpOrder"))
    if order is None or list(order.default or []) != list(XFORM_OPS):
        raise SelfCheckError(f"{path}.xformOpOrder: expected {list(XFORM_OPS)}")
    frames = set(expected)
    for name in XFORM_OPS:
        op = path.AppendProperty(name)
        spec = layer.GetAttributeAtPath(op)
        times = layer.ListTimeSamplesForPath(op) if spec is not None else []
        if spec is None or (spec.default is None) == (not times):
            raise SelfCheckError(f"{op}: needs either a default or time samples, not {'both' if times else 'neither'}")
        if times and (times[0] != expected[0] or times[-1] != expected[-1] or not frames.issuperset(times)):
            raise SelfCheckError(f"{op}: samples from {times[0]} to {times[-1]}, expected frames of "
                                 f"{expected[0]:g}..{expected[-1]:g} from the first to the last")


def _check_points(layer: Sdf.Layer, path: Sdf.Path, per_point: tuple[str, ...], animated: tuple[str, ...],
                  expected: list[float], bake: bool) -> int:
    count = _length(layer, path.AppendProperty("points"))
    if not count:
        raise SelfCheckError(f"{path}.points: missing or empty")
    for name in per_point:
        got = _length(layer, path.AppendProperty(name))
        if got != count:
            raise SelfCheckError(f"{path}.{name}: {got} elements, expected {count}")
    if _length(layer, path.AppendProperty("extent")) != 2:
        raise SelfCheckError(f"{path}.extent: not two corners")
    if bake:
        for name in animated:
            _samples(layer, path.AppendProperty(name), expected, count)
        _samples(layer, path.AppendProperty("extent"), expected, 2)
    return count
