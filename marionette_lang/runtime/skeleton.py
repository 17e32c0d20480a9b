"""A body as flat arrays: the joint table the runtime and the USD writer share.

Joints are the segments (DFS order) followed by nothing else; each leaf segment also
gets an end joint `<path>/<name>_end` placed at its distal end (SPEC section 6),
inserted right after its leaf so every parent still precedes its children.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Body


@dataclass(frozen=True)
class Skeleton:
    paths: tuple[str, ...]  # USD joint paths
    parents: np.ndarray  # (J,) int, -1 for the root
    segment_of: np.ndarray  # (J,) index of the body segment, or -1 for an end joint
    offsets: np.ndarray  # (J,) z offset of each joint from its parent joint: the parent's length
    lengths: np.ndarray  # (S,) segment lengths

    @property
    def size(self) -> int:
        return len(self.paths)

    @property
    def segment_joints(self) -> np.ndarray:
        return np.flatnonzero(self.segment_of >= 0)


def skeleton(body: Body) -> Skeleton:
    segs = body.segments
    has_child = {s.parent for s in segs}
    seg_path: list[str] = []
    paths: list[str] = []
    parents: list[int] = []
    segment_of: list[int] = []
    offsets: list[float] = []
    joint_of_seg: dict[int, int] = {}
    for i, seg in enumerate(segs):
        path = seg.name if seg.parent < 0 else f"{seg_path[seg.parent]}/{seg.name}"
        seg_path.append(path)
        joint_of_seg[i] = len(paths)
        paths.append(path)
        parents.append(-1 if seg.parent < 0 else joint_of_seg[seg.parent])
        segment_of.append(i)
        offsets.append(0.0 if seg.parent < 0 else segs[seg.parent].length)
        if i not in has_child:
            paths.append(f"{path}/{seg.name}_end")
            parents.append(joint_of_seg[i])
            segment_of.append(-1)
            offsets.append(seg.length)
    return Skeleton(tuple(paths), np.array(parents, dtype=np.int64), np.array(segment_of, dtype=np.int64),
                    np.array(offsets), np.array([s.length for s in segs]))
