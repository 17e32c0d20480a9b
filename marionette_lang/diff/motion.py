"""`--motion`: how far each joint moves from where it was, per scene and figure.

Both versions' figures are evaluated with the runtime's own sampling and FK (so the numbers
are what the USD will play) on the frames both versions' scenes share, in world space (the
figure's `at` and `facing` included). A joint's deviation is its largest distance between
the versions over those frames; below a nanometre counts as none.
"""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import Figure, Scene
from marionette_lang.diff.snapshot import Snapshot
from marionette_lang.diff.text import num
from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import skeleton

ZERO = 1e-9  # metres
CHUNK = 4096  # frames evaluated at once: bounded memory for long scenes


def joint_positions(figure: Figure, frames: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    """Joint paths and their (F, J, 3) world positions at scene frames."""
    skel = skeleton(figure.body)
    angles, root_at = sample_figure(figure, frames)
    place = placement_matrix(figure.at, figure.facing)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at), place)
    return skel.paths, world[..., :3, 3]


def deviations(a: Figure, b: Figure, first: int, last: int) -> list[tuple[float, str, int]]:
    """(metres, joint, frame) of each joint the two figures share whose position differs."""
    best: dict[str, tuple[float, int]] = {}
    for start in range(first, last + 1, CHUNK):
        frames = np.arange(start, min(last, start + CHUNK - 1) + 1, dtype=np.float64)
        paths_a, pos_a = joint_positions(a, frames)
        paths_b, pos_b = joint_positions(b, frames)
        index_b = {p: j for j, p in enumerate(paths_b)}
        for ja, path in enumerate(paths_a):
            jb = index_b.get(path)
            if jb is None:
                continue  # a joint of one version only: the body's lines say so
            dist = np.linalg.norm(pos_a[:, ja] - pos_b[:, jb], axis=1)
            r = int(np.argmax(dist))
            if dist[r] > best.get(path, (0.0, 0))[0]:
                best[path] = (float(dist[r]), int(frames[r]))
    return [(d, path.rsplit("/", 1)[-1], f) for path, (d, f) in best.items() if d > ZERO]


def motion_lines(old: Snapshot, new: Snapshot) -> list[str]:
    """Per scene and figure in both versions, joints by deviation, largest first."""
    lines: list[str] = []
    scenes_b = {s.name: s for s in new.program.scenes}
    for a in sorted(old.program.scenes, key=lambda s: s.name):
        b = scenes_b.get(a.name)
        if b is not None:
            lines += _scene(a, b)
    return lines


def _scene(a: Scene, b: Scene) -> list[str]:
    lines: list[str] = []
    first, last = max(a.start, b.start), min(a.end, b.end)
    figures_b = {f.name: f for f in b.figures}
    for fa in sorted(a.figures, key=lambda f: f.name):
        fb = figures_b.get(fa.name)
        if fb is None or first > last:
            continue
        for dist, joint, frame in sorted(deviations(fa, fb, first, last), key=lambda d: (-d[0], d[1])):
            lines.append(f"scene {a.name}: figure {fa.name}: joint {joint} moved {num(dist)}m at frame {frame}")
    return lines
