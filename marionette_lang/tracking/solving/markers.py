"""A lab's markers (C3D, TRC) through a tracker's marker set: `take "trial.c3d" via lab` (issue 14).

The file's points are matched to the tracker's markers by label (`core.names.label_key`: case,
padding and a `Subject:` prefix ignored), and the whole body is fitted to every marker seen in
each frame (runtime.solve.whole_body): skin markers sit centimetres off the joints, so the
per-segment walk, which needs each distal joint, does not apply. Markers the file lacks are left
out with a warning; the residuals are reported as OpenSim's inverse kinematics reports them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marionette_lang.core.inputs import InputError, read_bounded
from marionette_lang.core.ir import Body, RecordedAt, RecordingError, Tracker
from marionette_lang.core.names import label_key
from marionette_lang.core.take import Take
from marionette_lang.runtime.solve.whole_body import MarkerFit, Markers, fit_markers

Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # interchange's UP["y"]
RMS_WARNING = 0.02  # m
MAX_WARNING = 0.04  # m


@dataclass(frozen=True)
class MarkerRecording:
    """What `take ... via` needs (core.ir.Recorded), and the fit itself for reports."""

    angles: np.ndarray
    root_at: np.ndarray
    rate: float
    warnings: tuple[str, ...]
    fit: MarkerFit
    markers: Markers
    observed: np.ndarray  # (F, M, 3) metres, NaN where unseen
    recorded_at: RecordedAt | None = None  # a lab's file is never recorded in a scene


def read_points(path: Path) -> Take:
    """The points of a C3D or TRC file; RecordingError with the reader's own words."""
    suffix = path.suffix.lower()
    if suffix == ".c3d":
        from marionette_lang.interchange.c3d_import import C3dError, read_c3d

        try:
            return read_c3d(path)[0]
        except C3dError as exc:
            raise RecordingError(f"{exc.message} ({exc.code})") from None
        except OSError as exc:
            raise RecordingError(f"cannot read it: {exc.strerror or exc}") from None
    if suffix == ".trc":
        from marionette_lang.interchange.trc_import import MAX_TRC_BYTES, TrcError, read_trc

        try:
            data = read_bounded(path, MAX_TRC_BYTES)
        except InputError as exc:
            raise RecordingError(f"cannot read it: {exc}") from None
        try:
            return read_trc(data, str(path))[0]
        except TrcError as exc:
            raise RecordingError(f"line {exc.line}: {exc.message} ({exc.code})") from None
    raise RecordingError(f"`{suffix}` is not a marker file this build reads (C3D, TRC)")


def observed_markers(take: Take, tracker: Tracker) -> tuple[np.ndarray, list[str]]:
    """(F, M, 3) positions of the tracker's markers, NaN where the file has no such point or did
    not see it, and the names of the markers it lacks."""
    assert take.points is not None
    columns: dict[str, int] = {}
    for i, name in enumerate(take.names):
        columns.setdefault(label_key(name), i)
    out = np.full((take.frame_count, len(tracker.markers), 3), np.nan)
    lacking: list[str] = []
    for k, marker in enumerate(tracker.markers):
        column = columns.get(label_key(marker.label))
        if column is None:
            lacking.append(marker.name)
        else:
            out[:, k] = take.points[:, column]
    return out, lacking


def upright(observed: np.ndarray, tracker: Tracker) -> np.ndarray:
    """The points with +Z up: a tracker's `up y` file (OpenSim's TRC) is turned (x, y, z) -> (x, -z, y)."""
    return observed @ Y_UP.T if tracker.up == "y" else observed


def marker_model(tracker: Tracker) -> Markers:
    ms = tracker.markers
    return Markers(np.array([m.segment for m in ms], dtype=np.int64),
                   np.array([m.offset for m in ms], dtype=np.float64).reshape(len(ms), 3),
                   np.array([m.weight for m in ms], dtype=np.float64), tuple(m.name for m in ms))


def solve_markers(path: Path, tracker: Tracker, body: Body) -> MarkerRecording:
    """The marker file at `path` fitted with `tracker`'s marker set on `body`; RecordingError on bad input."""
    take = read_points(path)
    observed, lacking = observed_markers(take, tracker)
    observed = upright(observed, tracker)
    if len(lacking) == len(tracker.markers):
        shown = ", ".join(sorted(take.names)[:8]) + (", ..." if len(take.names) > 8 else "")
        raise RecordingError(f"none of tracker `{tracker.name}`'s {len(tracker.markers)} markers is in the file "
                             f"(its points: {shown}); match them with `label \"...\"`")
    markers = marker_model(tracker)
    fit = fit_markers(body, markers, observed)
    warnings = []
    if lacking:
        warnings.append(f"{len(lacking)} of {len(tracker.markers)} markers have no point in the file: "
                        + ", ".join(lacking[:10]) + (", ..." if len(lacking) > 10 else ""))
    if fit.rms > RMS_WARNING or fit.max > MAX_WARNING:  # OpenSim's best practice: RMS under 2 cm, max 2 to 4 cm
        worst = int(np.nanargmax(fit.marker_rms))
        warnings.append(f"marker residuals RMS {fit.rms * 1000:.1f} mm, max {fit.max * 1000:.1f} mm (worst marker "
                        f"`{markers.names[worst]}`, RMS {fit.marker_rms[worst] * 1000:.1f} mm): is the marker set "
                        "placed for this subject? (`marionette calibrate-subject`)")
    return MarkerRecording(fit.angles, fit.root_at, take.fps, tuple(warnings), fit, markers, observed)
