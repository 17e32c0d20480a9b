"""The numbers of a solve report: residuals per marker and frame, gaps, and time spent at the limits.

Computed once from plain arrays, so the index page's tables and the plots' legends say the same
thing, and a test can recompute each number from the same arrays without the page.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

AXES = "xyz"
TOUCH = np.radians(0.5)  # an angle this close to a bound counts as at the limit
WORST = 5  # frames listed in the worst-frames table

Limit = tuple[float, float] | None


@dataclass(frozen=True)
class Contact:
    """One bound of one joint axis that the take reached: how often and for how long at a stretch."""

    joint: str
    axis: str
    bound: str  # "low" or "high"
    value: float  # radians
    frames: int  # frames within TOUCH of the bound
    longest: int  # frames in the longest run of them


@dataclass(frozen=True)
class Worst:
    """A frame among the worst fitted: its residual RMS and max (metres) and the marker of the max."""

    frame: int
    rms: float
    max: float
    marker: str


@dataclass(frozen=True, eq=False)
class Summary:
    frames: int
    rate: float
    marker_names: tuple[str, ...]
    seen: np.ndarray | None  # (M,) share of frames each marker was seen
    longest_gap: np.ndarray | None  # (M,) frames in each marker's longest unseen run
    marker_rms: np.ndarray | None  # (M,) metres over the frames that saw the marker, NaN if none did
    marker_max: np.ndarray | None  # (M,)
    frame_rms: np.ndarray | None  # (F,) metres over the markers seen in the frame, NaN if none was
    frame_max: np.ndarray | None  # (F,)
    rms: float  # over every seen sample (NaN without residuals)
    max: float
    worst: tuple[Worst, ...]
    contacts: tuple[Contact, ...]


def longest_run(mask: np.ndarray) -> int:
    """The length of the longest run of True in a 1-D mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return int((stops - starts).max()) if len(starts) else 0


def _nan_stat(values: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """RMS and max over `axis` of the finite values, NaN where there is none (no warnings)."""
    seen = np.isfinite(values)
    count = seen.sum(axis=axis)
    zero = np.where(seen, values, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.where(count > 0, np.sqrt((zero**2).sum(axis=axis) / count), np.nan)
    top = np.where(count > 0, np.where(seen, values, -np.inf).max(axis=axis), np.nan)
    return rms, top


def contacts(joint_names: Sequence[str], angles: np.ndarray, limits: Sequence[Sequence[Limit]]) -> list[Contact]:
    """Every bound reached, in joint then axis order. A locked axis (low = high) is not a limit it
    touches but one it holds, and is left out, as are unbounded axes."""
    found = []
    for s, name in enumerate(joint_names):
        for a, limit in enumerate(limits[s]):
            if limit is None or not limit[1] > limit[0]:
                continue
            for bound, value, near in (("low", limit[0], angles[:, s, a] <= limit[0] + TOUCH),
                                       ("high", limit[1], angles[:, s, a] >= limit[1] - TOUCH)):
                if near.any():
                    found.append(Contact(name, AXES[a], bound, float(value), int(near.sum()), longest_run(near)))
    return found


def summarize(*, rate: float, joint_names: Sequence[str], angles: np.ndarray, limits: Sequence[Sequence[Limit]] | None,
              marker_names: Sequence[str] = (), residuals: np.ndarray | None = None,
              seen: np.ndarray | None = None) -> Summary:
    """The report's numbers; `residuals` (F, M) metres NaN where unseen, `seen` (F, M) booleans."""
    frames = len(angles)
    names = tuple(marker_names)
    share = gap = None
    if seen is not None:
        share = seen.mean(axis=0) if frames else np.zeros(seen.shape[1])
        gap = np.array([longest_run(~seen[:, m]) for m in range(seen.shape[1])], dtype=np.int64)
    m_rms = m_max = f_rms = f_max = None
    rms = top = float("nan")
    worst: list[Worst] = []
    if residuals is not None:
        m_rms, m_max = _nan_stat(residuals, 0)
        f_rms, f_max = _nan_stat(residuals, 1)
        every = residuals[np.isfinite(residuals)]
        if len(every):
            rms, top = float(np.sqrt((every**2).mean())), float(every.max())
        ranked = [f for f in np.argsort(-np.nan_to_num(f_rms, nan=-1.0), kind="stable") if np.isfinite(f_rms[f])]
        for f in ranked[:WORST]:
            row = np.where(np.isfinite(residuals[f]), residuals[f], -np.inf)
            worst.append(Worst(int(f), float(f_rms[f]), float(f_max[f]), names[int(row.argmax())]))
    found = contacts(joint_names, angles, limits) if limits is not None else []
    return Summary(frames, rate, names, share, gap, m_rms, m_max, f_rms, f_max, rms, top, tuple(worst), tuple(found))
