"""A BVH file's joints as local positions and rotations per frame, as Blender and bvhio read them.

A joint's position channels are its local position: each replaces that axis of its OFFSET (a
joint without them sits at its OFFSET). Constant ones are just its offset. One joint may move
relative to its parent, a child of the root: files with a ground-projected root above the hips
(position channels on every joint) move the hips so. That joint then carries the figure's root
motion, and the ground-projected root hangs from it by a moving local position, which
`reach` turns into two links of fixed length whose angles move. Any other joint that moves is
refused (E104): a segment has a fixed length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.core.diagnostics import Diagnostic, Span
from marionette_lang.interchange.bvh import Bvh, BvhError

_AXIS = {"X": 0, "Y": 1, "Z": 2}
STILL = 1e-6  # a position channel moves when it strays further than this (of the skeleton's size) from frame 0


@dataclass(frozen=True, eq=False)
class Node:
    """One joint in the tree the class is made from (parents before children)."""

    joint: int  # index into Bvh.joints
    parent: int  # index into the node list; -1 for the node under the figure's root
    offset: np.ndarray  # (3,) local position at frame 0, file units
    path: np.ndarray | None  # (F, 3) local position when it moves, else None
    turns: np.ndarray  # (3, 3, F) local rotation, element-major
    end: np.ndarray | None  # the End Site's offset


@dataclass(frozen=True, eq=False)
class Tree:
    nodes: tuple[Node, ...]
    translation: np.ndarray  # (F, 3) the top node's position in the file's frame, file units
    rest: np.ndarray  # (J, 3) every joint's rest (frame 0) local position, in file order, for the stature


def positions(bvh: Bvh, i: int) -> np.ndarray:
    """(F, 3) joint i's local positions: its position channels, each replacing its axis of the OFFSET."""
    joint = bvh.joints[i]
    out = np.broadcast_to(np.array(joint.offset, dtype=np.float64), (len(bvh.motion), 3)).copy()
    for k, ch in enumerate(joint.channels):
        if ch.endswith("position"):
            out[:, _AXIS[ch[0]]] = bvh.motion[:, joint.column + k]
    return out


def rotations(channels: tuple[str, ...], values: np.ndarray) -> np.ndarray:
    """(3, 3, F): the standard right-handed rotations of the channels, in the order listed.

    Element-major (each matrix entry's frames contiguous, as runtime.fk keeps transforms), and
    multiplying by a rotation about one axis only mixes two columns: a few operations on long
    contiguous rows per channel, several times faster than batched 3x3 products.
    """
    out = np.zeros((3, 3, len(values)))
    out[0, 0] = out[1, 1] = out[2, 2] = 1.0
    for k, name in enumerate(channels):
        if name.endswith("rotation"):
            a = np.radians(values[:, k])
            c, s = np.cos(a), np.sin(a)
            i = _AXIS[name[0]]
            j, n = (i + 1) % 3, (i + 2) % 3
            cj, cn = out[:, j].copy(), out[:, n]
            out[:, j] = cj * c + cn * s
            out[:, n] = cn * c - cj * s
    return out


def _moves(bvh: Bvh, i: int, pos: np.ndarray, size: float) -> tuple[str, int] | None:
    """The first channel and frame where joint i strays from its frame-0 position, or None."""
    joint = bvh.joints[i]
    for ch in joint.channels:
        if ch.endswith("position"):
            col = pos[:, _AXIS[ch[0]]]
            moved = np.flatnonzero(np.abs(col - col[0]) > STILL * size)
            if moved.size:
                return ch, int(moved[0])
    return None


def _refuse(bvh: Bvh, i: int, ch: str, frame: int, why: str) -> BvhError:
    joint = bvh.joints[i]
    line = int(bvh.frame_lines[frame])
    return BvhError([Diagnostic(
        "error", "E104", f"joint `{joint.name}` moves along its {ch} channel (frame {frame}, line {line}); {why}",
        Span(bvh.path, joint.span.line, joint.span.col, joint.span.end_line, joint.span.end_col),
        "only one joint, a child of the root, may move (it carries the figure's root motion); give the others "
        "constant position channels or none")])


def _mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-major (3, 3, F) products."""
    return np.einsum("ijf,jkf->ikf", a, b)


def tree(bvh: Bvh) -> Tree:
    """The nodes: file order, or re-rooted at the one child of the root that moves. Raises E104."""
    joints = bvh.joints
    pos = [positions(bvh, i) for i in range(len(joints))]
    rest = np.array([p[0] for p in pos])
    size = max(1.0, float(np.abs(rest[1:]).max(initial=0.0)))
    turns = [rotations(j.channels, bvh.motion[:, j.column: j.column + len(j.channels)]) for j in joints]
    movers = []
    for i in range(1, len(joints)):
        moved = _moves(bvh, i, pos[i], size)
        if moved is not None:
            if joints[i].parent != 0:
                raise _refuse(bvh, i, *moved, "it is not a child of the root")
            if movers:
                raise _refuse(bvh, i, *moved, f"so does `{joints[movers[0]].name}`")
            movers.append(i)
    ends = [np.array(j.end_site) if j.end_site is not None else None for j in joints]
    return rooted(tuple(j.parent for j in joints), pos, turns, ends, movers[0] if movers else None)


def rooted(parents: tuple[int, ...], pos: list[np.ndarray], turns: list[np.ndarray], ends: list[np.ndarray | None],
           top: int | None) -> Tree:
    """The nodes of joints given as local positions `pos[j]` (F, 3) and turns (3, 3, F), parents before
    children: in their order, or re-rooted at `top`, the one child of the root whose position moves (the
    caller has checked that no other moves). `import usd` builds its joints so too (interchange.usd_import)."""
    rest = np.array([p[0] for p in pos])
    if top is None:
        nodes = tuple(Node(i, parent, rest[i], None, turns[i], ends[i]) for i, parent in enumerate(parents))
        return Tree(nodes, pos[0], rest)
    count = len(parents)
    stop = next((k for k in range(top + 1, count) if not _below(parents, k, top)), count)
    order = [*range(top, stop), 0, *(k for k in range(1, count) if not top <= k < stop)]
    new = {old: n for n, old in enumerate(order)}
    root_turns = turns[0]
    # The mover's world transform: T(p_root) R_root T(p_top) R_top. It becomes the top node; the root
    # hangs from it at R_top^-1 (-p_top), turned by R_top^-1, so its world transform is unchanged.
    translation = pos[0] + np.einsum("ijf,fj->fi", root_turns, pos[top])
    back = turns[top].transpose(1, 0, 2)
    path = -np.einsum("ijf,fj->fi", back, pos[top])
    nodes = []
    for old in order:
        if old == top:
            nodes.append(Node(old, -1, rest[old], None, _mul(root_turns, turns[top]), ends[old]))
        elif old == 0:
            nodes.append(Node(0, new[top], path[0], path, back, ends[0]))
        else:
            nodes.append(Node(old, new[parents[old]], rest[old], None, turns[old], ends[old]))
    return Tree(tuple(nodes), translation, rest)


def _below(parents: tuple[int, ...], k: int, top: int) -> bool:
    while k > top:
        k = parents[k]
    return k == top


def _align_many(v: np.ndarray) -> np.ndarray:
    """(F, 3, 3): per frame, the minimal rotation turning +Z onto the unit vector v[f]."""
    out = np.empty((len(v), 3, 3))
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    down = z < -1.0 + 1e-12
    w = 1.0 / np.where(down, 1.0, 1.0 + z)
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = 1 - x * x * w, -x * y * w, x
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = -x * y * w, 1 - y * y * w, y
    out[:, 2, 0], out[:, 2, 1], out[:, 2, 2] = -x, -y, z
    out[down] = np.diag([1.0, -1.0, -1.0])
    return out


def reach(path: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Two links of length `a` each from the origin to `path[f]` (F, 3): `a` and each link's rotation,
    (F, 3, 3), the first's relative to the origin's frame and the second's relative to the first's.

    The links bend in the plane of the path and a fixed direction, so they turn smoothly where the path
    does; at the path's greatest distance they lie straight."""
    d = np.linalg.norm(path, axis=1)
    a = float(d.max()) / 2.0
    mean = path.mean(axis=0)
    u_far = mean / np.linalg.norm(mean) if np.linalg.norm(mean) > 1e-12 else np.array([0.0, 0.0, 1.0])
    u = np.where(d[:, None] > 1e-12 * max(a, 1.0), path / np.maximum(d, 1e-300)[:, None], u_far)
    ref = np.eye(3)[int(np.argmin(np.abs(u_far)))]  # the axis least along the path
    w = np.cross(u, ref)
    w /= np.linalg.norm(w, axis=1)[:, None]
    cos = np.clip(d / (2.0 * a), -1.0, 1.0)
    sin = np.sqrt(1.0 - cos * cos)
    first = _align_many(cos[:, None] * u + sin[:, None] * w)
    second = _align_many(cos[:, None] * u - sin[:, None] * w)
    return a, first, np.einsum("fji,fjk->fik", first, second)
