"""`diff --motion --plot OUT`: each joint's world-space deviation between two versions over the
frames their scenes share, one panel a figure both versions have (docs/diff.md).

The distances are those `diff --motion` reports the largest of: the runtime's sampling and FK,
the figure's placement included, joints matched by path. Beside the image goes OUT.csv, the data
behind it (frame, then `scene/figure/joint` columns in metres).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from marionette_lang.core.ir import Figure as Body
from marionette_lang.core.ir import Scene
from marionette_lang.graphs.draw import DPI, ROW, WIDTH, save_figure, style
from marionette_lang.runtime.evaluate import pose_figure

ZERO = 1e-9  # metres: below this a joint has not moved (as diff --motion counts it)
LEGEND = 8  # joints named in a panel's legend, largest deviation first


@dataclass(frozen=True)
class Deviation:
    scene: str
    figure: str
    frames: np.ndarray  # (F,) shared scene frames
    joints: tuple[str, ...]  # the joints that deviate, largest first
    metres: np.ndarray  # (F, J)


def joint_positions(figure: Body, frames: np.ndarray) -> tuple[tuple[str, ...], np.ndarray]:
    posed = pose_figure(figure, frames)
    return posed.skel.paths, (posed.placement @ posed.transforms)[..., :3, 3]


def figure_deviation(scene: str, a: Body, b: Body, first: int, last: int) -> Deviation:
    frames = np.arange(first, last + 1, dtype=np.float64)
    paths_a, pos_a = joint_positions(a, frames)
    paths_b, pos_b = joint_positions(b, frames)
    index_b = {p: j for j, p in enumerate(paths_b)}
    shared = [(ja, index_b[p], p) for ja, p in enumerate(paths_a) if p in index_b]
    dist = np.stack([np.linalg.norm(pos_a[:, ja] - pos_b[:, jb], axis=1) for ja, jb, _ in shared], axis=1) \
        if shared else np.zeros((len(frames), 0))
    peak = dist.max(axis=0) if len(frames) else np.zeros(len(shared))
    order = [k for k in np.argsort(-peak, kind="stable") if peak[k] > ZERO]
    return Deviation(scene, a.name, frames, tuple(shared[k][2] for k in order), dist[:, order])


def deviations(old: Sequence[Scene], new: Sequence[Scene]) -> list[Deviation]:
    """Per scene and figure both versions have (by name, sorted), over the frames both scenes have."""
    out: list[Deviation] = []
    scenes_b = {s.name: s for s in new}
    for a in sorted(old, key=lambda s: s.name):
        b = scenes_b.get(a.name)
        if b is None:
            continue
        first, last = max(a.start, b.start), min(a.end, b.end)
        figures_b = {f.name: f for f in b.figures}
        for fa in sorted(a.figures, key=lambda f: f.name):
            fb = figures_b.get(fa.name)
            if fb is not None and first <= last:
                out.append(figure_deviation(a.name, fa, fb, first, last))
    return out


def deviation_figure(found: list[Deviation]) -> Figure:
    rows = max(len(found), 1)
    with style():
        fig = Figure(figsize=(WIDTH, 0.9 + ROW * rows), dpi=DPI, layout="constrained")
        panels = fig.subplots(rows, 1, squeeze=False)[:, 0]
        for ax, dev in zip(panels, found, strict=False):
            for k, joint in enumerate(dev.joints):
                ax.plot(dev.frames, dev.metres[:, k], lw=1.1, gid=f"{dev.scene}/{dev.figure}/{joint}",
                        label=joint.rsplit("/", 1)[-1] if k < LEGEND else None)
            ax.set_title(f"scene {dev.scene}, figure {dev.figure}"
                         + ("" if dev.joints else ": no joint moved"), fontsize=8.5)
            ax.set_ylabel("deviation (m)")
            ax.set_xlabel("scene frame")
            ax.margins(x=0)
            if dev.joints:
                ax.legend(loc="upper right", fontsize=7, ncols=2, framealpha=0.8)
        if not found:
            panels[0].set_title("no figure in both versions")
        fig.suptitle("joint deviation between the versions, per frame", fontsize=9)
    return fig


def deviation_table(found: list[Deviation]) -> str:
    """Frame, then one column a deviating joint (`scene/figure/joint`); a frame a panel lacks is empty."""
    frames = sorted({int(f) for dev in found for f in dev.frames})
    columns = [(dev, k) for dev in found for k in range(len(dev.joints))]
    lines = [",".join(["frame"] + [f"{dev.scene}/{dev.figure}/{dev.joints[k]}" for dev, k in columns])]
    rows = {dev.scene + "/" + dev.figure: {int(f): i for i, f in enumerate(dev.frames)} for dev in found}
    for frame in frames:
        cells = [str(frame)]
        for dev, k in columns:
            i = rows[dev.scene + "/" + dev.figure].get(frame)
            cells.append("" if i is None else repr(float(dev.metres[i, k])))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write_deviation_plot(old: Sequence[Scene], new: Sequence[Scene], out: Path) -> Path:
    """Draw and write the plot and its table (OUT.csv); the table's path."""
    from marionette_lang.core.outputs import write_text_atomic

    found = deviations(old, new)
    save_figure(deviation_figure(found), out)
    table = out.with_suffix(".csv")
    write_text_atomic(table, deviation_table(found))
    return table
