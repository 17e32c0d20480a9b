"""A check of the written file before it is renamed into place.

The USD validators do not compare array sizes with the joint list or count time
samples, so a writer bug could slip through them; this reads the file back.
"""

from __future__ import annotations

from pathlib import Path

from pxr import Sdf

from marionette_lang.compiler.ir import Scene
from marionette_lang.usd.arrays import FigureArrays


class SelfCheckError(RuntimeError):
    """The file on disk does not hold what was meant to be written: a bug, not bad input."""


def check_layer(path: Path, scene: Scene, arrays: list[FigureArrays]) -> None:
    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    if layer is None:
        raise SelfCheckError(f"cannot reopen {path}")
    frames = scene.frame_count
    for figure, arr in zip(scene.figures, arrays, strict=True):
        motion = Sdf.Path(f"/{scene.name}/{figure.name}/Skeleton/Motion")
        joints = layer.GetAttributeAtPath(motion.AppendProperty("joints"))
        if joints is None or len(joints.default) != arr.skel.size:
            raise SelfCheckError(f"{motion}: joints do not match the skeleton")
        for name in ("translations", "rotations", "scales"):
            attr_path = motion.AppendProperty(name)
            times = layer.ListTimeSamplesForPath(attr_path)
            if len(times) != frames or times[0] != scene.start or times[-1] != scene.end:
                raise SelfCheckError(f"{attr_path}: {len(times)} time samples, expected {frames}")
            for t in times:
                if len(layer.QueryTimeSample(attr_path, t)) != arr.skel.size:
                    raise SelfCheckError(f"{attr_path} at {t}: wrong number of joints")
