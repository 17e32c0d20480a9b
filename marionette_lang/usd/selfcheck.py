"""A check of the written file before it is renamed into place.

The USD validators do not compare array sizes with the joint list or count time
samples, so a writer bug could slip through them; this reads the file back.
"""

from __future__ import annotations

from pathlib import Path

from pxr import Sdf

from marionette_lang.core.ir import Scene
from marionette_lang.usd.arrays import FigureArrays
from marionette_lang.usd.geometry import expected_counts


class SelfCheckError(RuntimeError):
    """The file on disk does not hold what was meant to be written: a bug, not bad input."""


def check_layer(path: Path, scene: Scene, arrays: list[FigureArrays], bake: bool = False) -> None:
    """Every animated attribute has one sample at each frame of the scene, each with one
    element per joint, and the joint list matches the skeleton. Each figure's `Cloud` and
    `Sticks` hold one value per point in every per-point array (and, baked, in every frame's
    sample), one curve of two vertices per stick, and the binding only when not baked.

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
        _check_geometry(layer, root.AppendChild("Cloud"), cloud_count, ("normals", "widths", "primvars:displayColor"),
                        ("points", "normals"), expected, bake)
        _check_geometry(layer, root.AppendChild("Sticks"), 2 * stick_count, (), ("points",), expected, bake)
        counts = layer.GetAttributeAtPath(root.AppendChild("Sticks").AppendProperty("curveVertexCounts"))
        if counts is None or counts.default is None or list(counts.default) != [2] * stick_count:
            raise SelfCheckError(f"{root}/Sticks: curveVertexCounts is not {stick_count} curves of 2 vertices")


def _length(layer: Sdf.Layer, path: Sdf.Path) -> int | None:
    spec = layer.GetAttributeAtPath(path)
    return None if spec is None or spec.default is None else len(spec.default)


def _check_geometry(layer: Sdf.Layer, prim_path: Sdf.Path, count: int, per_point: tuple[str, ...],
                    animated: tuple[str, ...], expected: list[float], bake: bool) -> None:
    prim = layer.GetPrimAtPath(prim_path)
    if prim is None:
        raise SelfCheckError(f"{prim_path}: missing")
    bound = prim.HasInfo("apiSchemas") or any(p.name.startswith(("skel:", "primvars:skel:")) for p in prim.properties)
    if bake == bound:
        raise SelfCheckError(f"{prim_path}: " + ("baked but still bound to the skeleton" if bake
                                                 else "not bound to the skeleton"))
    skel = ("primvars:skel:jointIndices", "primvars:skel:jointWeights")
    for name in ("points", *per_point, *(() if bake else skel)):
        got = _length(layer, prim_path.AppendProperty(name))
        if got != count:
            raise SelfCheckError(f"{prim_path}.{name}: {got} elements, expected {count}")
    if _length(layer, prim_path.AppendProperty("extent")) != 2:
        raise SelfCheckError(f"{prim_path}.extent: not two corners")
    if not bake:
        return
    for name in (*animated, "extent"):
        attr_path = prim_path.AppendProperty(name)
        spec = layer.GetAttributeAtPath(attr_path)
        samples = spec.GetInfo("timeSamples") if spec is not None and spec.HasInfo("timeSamples") else {}
        if sorted(samples) != expected:
            raise SelfCheckError(f"{attr_path}: {len(samples)} time samples, expected {len(expected)}")
        want = 2 if name == "extent" else count
        if set(map(len, samples.values())) != {want}:
            bad = next(t for t, v in sorted(samples.items()) if len(v) != want)
            raise SelfCheckError(f"{attr_path} at {bad}: {len(samples[bad])} elements, expected {want}")
