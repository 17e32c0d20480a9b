"""Low-pass filters for tracked points, and points derived from others (docs/gap-filling.md).

Tracked positions carry sensor noise that would turn into jitter in the solved angles, so they
are smoothed before solving. Offline, a Butterworth filter runs forward and backward
(`sosfiltfilt`): no phase lag, so a filtered marker does not trail the real one. Live, only the
past is known, so `CausalLowpass` runs forward only and lags by `latency_frames`.

Missing samples are NaN. A filter cannot run through a gap (NaN would poison every later
output), so the offline filter smooths each run of seen samples on its own and leaves NaN as
NaN; fill gaps first (`tracking.solving.gaps`) to filter through them.
"""

from __future__ import annotations

import numpy as np
from scipy import signal


def _design(fps: float, cutoff_hz: float, order: int) -> np.ndarray:
    if not 0 < cutoff_hz < fps / 2:
        raise ValueError(f"cutoff {cutoff_hz:g} Hz must lie between 0 and the Nyquist rate {fps / 2:g} Hz")
    if order < 1:
        raise ValueError(f"filter order {order} must be at least 1")
    return np.asarray(signal.butter(order, cutoff_hz, btype="low", fs=fps, output="sos"))


def padding(fps: float, cutoff_hz: float, order: int = 2) -> int:
    """Samples `sosfiltfilt` mirrors at each end; runs of at most padding + 1 samples stay unfiltered."""
    sos = _design(fps, cutoff_hz, order)
    poles_at_origin = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    return 3 * (2 * len(sos) + 1 - poles_at_origin)


def _runs(seen: np.ndarray) -> list[tuple[int, int, int]]:
    """(marker, start, stop) for each run of seen frames; seen is (F, N) bool."""
    edges = np.diff(np.pad(seen.astype(np.int8), ((1, 1), (0, 0))), axis=0).T  # (N, F + 1)
    markers, starts = np.nonzero(edges == 1)
    _, stops = np.nonzero(edges == -1)  # row-major order pairs each start with its stop
    return list(zip(markers.tolist(), starts.tolist(), stops.tolist(), strict=True))


def lowpass_offline(points: np.ndarray, fps: float, cutoff_hz: float, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass of (F, N, 3) points, run by run of seen samples.

    `cutoff_hz` is the single pass's -3 dB frequency; forward and backward together attenuate
    it by 6 dB and roll off twice as steeply (order 2 gives a 4th-order response). A run of
    seen samples no longer than `padding(...) + 1` frames (11 at order 2) is too short to
    filter without inventing its ends, so it is returned unfiltered; NaN stays NaN.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f"points must be frames x points x 3, not {points.shape}")
    sos, pad = _design(fps, cutoff_hz, order), padding(fps, cutoff_hz, order)
    out = points.copy()
    seen = np.isfinite(points).all(axis=2)
    groups: dict[tuple[int, int], list[int]] = {}
    for marker, start, stop in _runs(seen):
        if stop - start > pad + 1:
            groups.setdefault((start, stop), []).append(marker)
    for (start, stop), markers in groups.items():  # markers seen over the same frames filter together
        out[start:stop, markers] = signal.sosfiltfilt(sos, points[start:stop, markers], axis=0, padlen=pad)
    return out


class CausalLowpass:
    """A live Butterworth low-pass: one frame in, one frame out, O(1) work per frame.

    Each coordinate carries its own filter state. A channel starts (and restarts after more
    than `reset_after` missing frames) at the steady state of its first sample, so it does
    not ramp up from the origin; through a shorter gap its state is held and its output is
    NaN. The output lags the input: `latency_frames` is the group delay at low frequencies,
    where body motion lives (order 2 at 6 Hz cutoff, 100 Hz: about 3.7 frames).
    """

    __slots__ = ("_coef", "_missing", "_sos", "_started", "_steady", "_zi", "reset_after")

    def __init__(self, points: int, fps: float, cutoff_hz: float, order: int = 2, reset_after: int = 10):
        self._sos = _design(fps, cutoff_hz, order)
        self._coef = [tuple(float(c) for c in section) for section in self._sos]  # b0 b1 b2 a0 (1) a1 a2
        self._steady = signal.sosfilt_zi(self._sos)[:, :, None, None]  # (sections, 2, 1, 1)
        self._zi = np.zeros((len(self._sos), 2, points, 3))
        self._started = np.zeros(points, dtype=bool)
        self._missing = np.zeros(points, dtype=np.int64)
        self.reset_after = reset_after

    @property
    def latency_frames(self) -> float:
        """Group delay in frames near 0 Hz (the lag of slow motion)."""
        b, a = signal.sos2tf(self._sos)
        _, delay = signal.group_delay((b, a), w=[1e-4])
        return float(delay[0])

    def step(self, frame: np.ndarray) -> np.ndarray:
        """Filter one (N, 3) frame; NaN points come out NaN and leave their state untouched."""
        frame = np.asarray(frame, dtype=np.float64)
        if frame.shape != self._zi.shape[2:]:
            raise ValueError(f"frame must be {self._zi.shape[2:]}, not {frame.shape}")
        seen = np.isfinite(frame).all(axis=1)
        fresh = seen & (~self._started | (self._missing > self.reset_after))
        if fresh.any():
            self._zi[:, :, fresh] = self._steady * frame[fresh][None, None]
            self._started |= fresh
        # scipy's sosfilt (transposed direct form II) written out for one sample: the call costs
        # tens of microseconds of checks a frame, the arithmetic a few.
        y = np.where(seen[:, None], frame, 0.0)
        keep = seen[:, None]
        for (b0, b1, b2, _, a1, a2), z in zip(self._coef, self._zi, strict=True):
            x, y = y, b0 * y + z[0]
            np.copyto(z[0], b1 * x - a1 * y + z[1], where=keep)
            np.copyto(z[1], b2 * x - a2 * y, where=keep)
        self._missing = np.where(seen, 0, self._missing + 1)
        return np.where(keep, y, np.nan)


def midpoint(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The point halfway between a and b (center hip from the hips, ...); NaN where either is missing."""
    mid = (np.asarray(a, dtype=np.float64) + np.asarray(b, dtype=np.float64)) / 2
    return np.where(np.isfinite(mid).all(axis=-1, keepdims=True), mid, np.nan)


def with_midpoints(points: np.ndarray, names: tuple[str, ...],
                   derived: dict[str, tuple[str, str]]) -> tuple[np.ndarray, tuple[str, ...]]:
    """Append derived midpoints, e.g. {"center_hip": ("left_hip", "right_hip")}, as extra points."""
    where = {n: i for i, n in enumerate(names)}
    missing = sorted({p for pair in derived.values() for p in pair} - set(where))
    if missing:
        raise KeyError(f"no point named {', '.join(missing)}")
    extra = [midpoint(points[:, where[a]], points[:, where[b]]) for a, b in derived.values()]
    if not extra:
        return np.asarray(points, dtype=np.float64), names
    return np.concatenate([points, np.stack(extra, axis=1)], axis=1), (*names, *derived)
