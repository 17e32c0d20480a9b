"""`write_report`: one solved take's figures and index page, written into a folder as a whole."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from marionette_lang.report import plots
from marionette_lang.report.folder import INDEX, write_folder
from marionette_lang.report.index import page
from marionette_lang.report.summary import Limit, Summary, summarize

GROUP = 6  # joints per angles figure when no parents are given


def chains(parents: Sequence[int]) -> list[list[int]]:
    """The joints cut into limbs for the angles figures: a chain runs from a joint whose parent
    branches (or is the root) down while each joint has one child. std.human gives the center hip,
    each leg from its hip, the spine, each arm from its clavicle, and the neck with the head."""
    children: dict[int, list[int]] = {}
    for s, p in enumerate(parents):
        children.setdefault(p, []).append(s)
    out = []
    for s, p in enumerate(parents):
        if p < 0 or len(children.get(p, [])) != 1:
            chain = [s]
            while len(children.get(chain[-1], [])) == 1:
                chain.append(children[chain[-1]][0])
            out.append(chain)
    return out


def _check(frames: int, joints: int, angles: np.ndarray, names: Sequence[str], limits: object, columns: int,
           residuals: np.ndarray | None, seen: np.ndarray | None) -> None:
    if angles.ndim != 3 or angles.shape[1:] != (joints, 3) or frames == 0:
        raise ValueError(f"angles must be (frames >= 1, {joints}, 3), not {angles.shape}")
    if limits is not None and len(limits) != joints:  # type: ignore[arg-type]
        raise ValueError(f"{len(limits)} limits for {joints} joints")  # type: ignore[arg-type]
    for what, array in (("residuals", residuals), ("gaps", seen)):
        if array is not None and array.shape != (frames, columns):
            raise ValueError(f"{what} must be (frames, markers) = ({frames}, {columns}), not {array.shape}")
    if columns != len(names):
        raise ValueError(f"{len(names)} marker names for {columns} markers")


def write_report(folder: Path, *, rate: float, joint_names: Sequence[str], angles: np.ndarray,
                 limits: Sequence[Sequence[Limit]] | None = None, marker_names: Sequence[str] = (),
                 residuals: np.ndarray | None = None, gaps: np.ndarray | None = None,
                 parents: Sequence[int] | None = None, title: str = "solve report") -> Summary:
    """Write the report of one take into `folder`, replacing it whole (report.folder); the numbers.

    `angles` (F, S, 3) radians at `rate` Hz; `limits` per joint and axis (lo, hi) radians or None;
    `residuals` (F, M) metres, NaN where a marker was unseen; `gaps` (F, M) True where it was seen
    (by default where its residual is finite); `parents` groups the joints into limbs for the
    angles figures (else GROUP at a time). Whether `folder` may be replaced is the caller's check
    (`problem`)."""
    angles = np.asarray(angles, dtype=np.float64)
    res = None if residuals is None else np.asarray(residuals, dtype=np.float64)
    seen = np.asarray(gaps, dtype=bool) if gaps is not None else None if res is None else np.isfinite(res)
    columns = len(marker_names) if res is None and seen is None else (res if res is not None else seen).shape[-1]
    _check(len(angles), len(joint_names), angles, marker_names, limits, columns, res, seen)
    if not rate > 0:
        raise ValueError(f"the rate must be positive, not {rate}")
    summary = summarize(rate=rate, joint_names=joint_names, angles=angles, limits=limits, marker_names=marker_names,
                        residuals=res, seen=seen)
    groups = chains(parents) if parents is not None else [list(range(k, min(k + GROUP, len(joint_names))))
                                                          for k in range(0, len(joint_names), GROUP)]

    def build(tmp: Path) -> None:
        figures = []
        with plots.style():
            if res is not None and len(marker_names):
                plots.residuals_figure(tmp / "residuals.png", summary, res)
                figures.append(("residuals.png", "marker residuals over time"))
            if seen is not None and len(marker_names):
                plots.gaps_figure(tmp / "gaps.png", summary, seen)
                figures.append(("gaps.png", "gaps: when each marker was unseen"))
            for k, chain in enumerate(groups, 1):
                names = [joint_names[s] for s in chain]
                caption = f"joint angles: {names[0]}" + (f" to {names[-1]}" if len(names) > 1 else "")
                name = f"angles-{k:02d}-{names[0]}.png"
                plots.angles_figure(tmp / name, caption, rate, names, angles[:, chain],
                                    None if limits is None else [limits[s] for s in chain])
                figures.append((name, caption))
        (tmp / INDEX).write_text(page(title, summary, figures), encoding="utf-8")

    write_folder(folder, build)
    return summary
