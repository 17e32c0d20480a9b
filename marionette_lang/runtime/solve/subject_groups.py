"""Which segments share a length scale in subject calibration, and where the scaled body stands.

A segment's length shows in markers only through the segments below it (the child's proximal joint
sits at the parent's distal end), so a leaf's length, or that of a segment with no marker below it,
cannot be fitted: such a segment joins its parent's group and is scaled with it, as OpenSim scales a
hand with the forearm's factor when nothing marks the finger tips.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton

GROUPINGS = ("segment", "chain", "body")


def chains(body: Body) -> np.ndarray:
    """(S,) the chain of each segment: a run from a branch point (or the root) through only children."""
    segs = body.segments
    children = np.bincount([s.parent for s in segs if s.parent >= 0], minlength=len(segs))
    chain = np.arange(len(segs))
    for i, s in enumerate(segs):
        p = s.parent
        if p > 0 and children[p] == 1 and segs[p].length > 0:
            chain[i] = chain[p]
    return chain


def scale_groups(body: Body, marker_segments: np.ndarray, weights: np.ndarray,
                 grouping: str | Mapping[str, str], symmetric: bool) -> tuple[np.ndarray, tuple[tuple[str, ...], ...]]:
    """(S,) group index of each segment (-1 for a zero-length one, which stays zero) and each group's
    segment names. `grouping` is "segment", "chain", "body" or a map from segment name to a group name
    (segments it leaves out are their own groups); `symmetric` joins `left_X` with `right_X`; a segment
    whose length no marker shows joins its parent's group."""
    segs = body.segments
    names = body.names
    if isinstance(grouping, str):
        if grouping not in GROUPINGS:
            raise ValueError(f"grouping must be one of {', '.join(GROUPINGS)} or a map, not {grouping!r}")
        key: list[object] = {"segment": list(range(len(segs))), "chain": list(chains(body)),
                             "body": [0] * len(segs)}[grouping]
    else:
        unknown = sorted(set(grouping) - set(names))
        if unknown:
            raise ValueError(f"grouping names segments `{body.name}` does not have: {', '.join(unknown)}")
        key = [("named", grouping[n]) if n in grouping else ("own", i) for i, n in enumerate(names)]
    up = list(range(len(segs)))  # union-find over segments

    def find(i: int) -> int:
        while up[i] != i:
            up[i] = up[up[i]]
            i = up[i]
        return i

    def join(a: int, b: int) -> None:
        up[find(a)] = find(b)

    first: dict[object, int] = {}
    for i, k in enumerate(key):
        join(i, first.setdefault(k, i))
    if symmetric:
        for i, n in enumerate(names):
            if n.startswith("left_") and "right_" + n[5:] in names:
                join(names.index("right_" + n[5:]), i)
    below = np.zeros(len(segs), dtype=bool)  # some fitted marker rides strictly below the segment
    for s in {int(s) for s, w in zip(marker_segments, weights, strict=True) if w > 0}:
        p = segs[s].parent
        while p >= 0:
            below[p] = True
            p = segs[p].parent
    label = [find(i) for i in range(len(segs))]
    for i, s in enumerate(segs):  # parents first, so a parent's label is final before its children read it
        if s.length > 0 and not below[i] and s.parent >= 0 and segs[s.parent].length > 0:
            label[i] = label[s.parent]
    roots: dict[int, int] = {}
    member = np.full(len(segs), -1, dtype=np.int64)
    for i, s in enumerate(segs):
        if s.length > 0:
            member[i] = roots.setdefault(label[i], len(roots))
    groups = tuple(tuple(n for n, g in zip(names, member, strict=True) if g == k) for k in range(len(roots)))
    return member, groups


def scaled(body: Body, lengths: np.ndarray) -> Body:
    """`body` with new segment lengths, its root's rest height moved so that its lowest rest-pose joint
    stays as high as the body's own (std.human's soles stay on the ground)."""
    out = with_lengths(body, lengths)
    drop = _lowest(body) - _lowest(out)
    x, y, z = body.root_at
    return replace(out, root_at=(x, y, z + drop))


def with_lengths(body: Body, lengths: np.ndarray) -> Body:
    """`body` with new segment lengths and nothing else changed."""
    return replace(body, segments=tuple(replace(s, length=float(v)) for s, v in zip(body.segments, lengths,
                                                                                     strict=True)))


def _lowest(body: Body) -> float:
    skel = skeleton(body)
    rest = np.array([[s.rest for s in body.segments]], dtype=np.float64)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, rest), np.array([body.root_at])))
    return float(world[0, :, 2, 3].min())
