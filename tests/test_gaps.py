"""Filtering and gap filling (tracking.solving.filters, tracking.solving.gaps) against the real Vicon file.

The acceptance test blanks 0.2 s windows of the right elbow marker where it was seen, fills
them and compares with what the cameras saw; linear interpolation on the same windows is the
baseline to beat. Markers (PROVENANCE.md): ACRO_tip (acromion), EPICl/EPICm (lateral/medial
epicondyle), STYLr/STYLu (radial/ulnar styloid), WRIST.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.interchange.c3d_import import read_c3d
from marionette_lang.tracking.solving.filters import CausalLowpass, lowpass_offline, midpoint, padding, with_midpoints
from marionette_lang.tracking.solving.gaps import (
    HISTORY,
    RIGID,
    TWO_BONE,
    UNFILLED,
    Anatomy,
    Chain,
    fill_gaps,
    two_bone,
)

VICON = Path(__file__).resolve().parent / "data" / "pyomeca" / "markers_analogs.c3d"
FPS = 100.0
ARM = ("ACRO_tip", "EPICl", "STYLr")
CONTEXT = 4  # seen frames kept on each side of a blanked window


@pytest.fixture(scope="module")
def vicon() -> tuple[np.ndarray, tuple[str, ...]]:
    take, missing = read_c3d(VICON)
    assert take.points is not None and take.fps == FPS and missing == 305
    return take.points, tuple(n.split(":")[-1] for n in take.names)


def pick(vicon: tuple[np.ndarray, tuple[str, ...]], names: tuple[str, ...]) -> np.ndarray:
    points, all_names = vicon
    return points[:, [all_names.index(n) for n in names]]


def windows(seen: np.ndarray, width: int, offset: int) -> list[int]:
    """Starts of width-frame windows, fully seen with CONTEXT seen frames either side, 2*width apart."""
    starts, s = [], CONTEXT + offset
    while s + width + CONTEXT <= len(seen):
        if seen[s - CONTEXT:s + width + CONTEXT].all():
            starts.append(s)
            s += 2 * width
        else:
            s += 1
    return starts


def blank_and_fill(points: np.ndarray, names: tuple[str, ...], target: int, width: int, model: Anatomy,
                   **options: float) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Errors (m) of our fill and of linear interpolation over every blanked frame; methods used."""
    seen = np.isfinite(points).all(axis=(1, 2))
    ours, linear, methods = [], [], []
    for offset in range(0, 2 * width, 10):
        starts = windows(seen, width, offset)
        holed = points.copy()
        for s in starts:
            holed[s:s + width, target] = np.nan
        filled, report = fill_gaps(holed, FPS, names, model, **options)
        methods += [g.method for g in report.gaps if g.point == names[target] and g.start in starts]
        for s in starts:
            t, truth = np.arange(s, s + width), points[s:s + width, target]
            ends = points[[s - 1, s + width], target]
            line = np.stack([np.interp(t, [s - 1, s + width], ends[:, k]) for k in range(3)], 1)
            ours.append(np.linalg.norm(filled[t, target] - truth, axis=1))
            linear.append(np.linalg.norm(line - truth, axis=1))
    return np.concatenate(ours), np.concatenate(linear), methods


# --- acceptance: 0.2 s elbow windows on the real file ---------------------------------------------

@pytest.mark.parametrize("short_gap, method", [(0.2, HISTORY), (0.0, TWO_BONE)])
def test_elbow_windows_beat_linear_interpolation(vicon, short_gap: float, method: str) -> None:
    points = pick(vicon, ARM)
    ours, linear, methods = blank_and_fill(points, ARM, 1, 20, Anatomy(chains=(Chain(*ARM),)), short_gap=short_gap)
    ours_mm, linear_mm = 1000 * np.median(ours), 1000 * np.median(linear)
    print(f"EPICl, {len(ours) // 20} windows of 0.2 s by {method}: median {ours_mm:.2f} mm, linear {linear_mm:.2f} mm")
    assert len(ours) // 20 >= 50 and set(methods) == {method}
    assert 5 < linear_mm < 10  # the windows hold real motion (the issue: linear gives about 9 mm)
    assert ours_mm <= 5.0 and ours_mm < linear_mm / 3


def test_elbow_centre_between_epicondyles(vicon) -> None:
    """The joint centres as derived midpoints; the wrist is NaN wherever STYLu was hidden."""
    names = ("ACRO_tip", "EPICl", "EPICm", "STYLr", "STYLu")
    points, derived = with_midpoints(pick(vicon, names), names,
                                     {"elbow": ("EPICl", "EPICm"), "wrist": ("STYLr", "STYLu")})
    arm = ("ACRO_tip", "elbow", "wrist")
    points = points[:, [derived.index(n) for n in arm]]
    assert np.isnan(points[:, 2, 0]).sum() == 29
    ours, linear, methods = blank_and_fill(points, arm, 1, 20, Anatomy(chains=(Chain(*arm),)), short_gap=0.0)
    assert set(methods) == {TWO_BONE}
    assert 1000 * np.median(ours) <= 5.0 and np.median(ours) < np.median(linear) / 3


def test_long_gaps_need_anatomy(vicon) -> None:
    """Over 0.6 s a free spline drifts (about 15 mm); the two bones hold the elbow (about 6 mm)."""
    points = pick(vicon, ARM)
    chain, _, methods = blank_and_fill(points, ARM, 1, 60, Anatomy(chains=(Chain(*ARM),)))
    spline, linear, plain = blank_and_fill(points, ARM, 1, 60, Anatomy())
    assert set(methods) == {TWO_BONE} and set(plain) == {HISTORY}
    assert np.median(chain) < 0.6 * np.median(spline) < np.median(linear)
    assert np.median(chain) < 0.010


def test_swivel_follows_a_swinging_forearm(vicon) -> None:
    """Frames 420-459: the shoulder-wrist axis swings about 90 degrees. A lab-fixed swivel
    reference spins there (errors of 250 mm); the basis carried with the axis does not."""
    points = pick(vicon, ARM)
    holed = points.copy()
    holed[420:460, 1] = np.nan
    filled, report = fill_gaps(holed, FPS, ARM, Anatomy(chains=(Chain(*ARM),)))
    assert [g.method for g in report.gaps] == [TWO_BONE]
    assert np.linalg.norm(filled[420:460, 1] - points[420:460, 1], axis=1).max() < 0.02


def test_short_gaps_by_history(vicon) -> None:
    """5-frame gaps in every marker seen throughout: the spline is well under a millimetre."""
    points, names = vicon
    whole = np.isfinite(points).all(axis=(0, 2))
    chosen = points[:, whole]
    errors, linear = [], []
    for target in range(chosen.shape[1]):
        ours, line, methods = blank_and_fill(chosen, tuple(np.array(names)[whole]), target, 5, Anatomy())
        assert set(methods) == {HISTORY}
        errors.append(ours)
        linear.append(line)
    assert 1000 * np.median(np.concatenate(errors)) < 0.5
    assert np.median(np.concatenate(errors)) < 0.5 * np.median(np.concatenate(linear))


# --- anatomy -------------------------------------------------------------------------------------

def test_two_bone_geometry() -> None:
    """Bone lengths are kept exactly, and a seen elbow is rebuilt from its own swivel."""
    rng = np.random.default_rng(5)
    a = rng.normal(size=(200, 3))
    b = a + 0.30 * _unit(rng.normal(size=(200, 3)))
    c = b + 0.25 * _unit(rng.normal(size=(200, 3)))
    axis0, ref = _unit(c[0] - a[0]), _unit(b[0] - a[0])
    up, low = np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1)
    u = _unit(c - a)
    # the swivel of the true elbow, in the same basis two_bone uses (swivel 0 rebuilds the reference)
    zero, _ = two_bone(a, c, up, low, np.zeros(200), axis0, ref)
    e1 = _unit(zero - a - np.sum((zero - a) * u, 1, keepdims=True) * u)
    off = b - a - np.sum((b - a) * u, 1, keepdims=True) * u
    swivel = np.arctan2(np.sum(np.cross(e1, off) * u, 1), np.sum(e1 * off, 1))
    joint, clamped = two_bone(a, c, up, low, swivel, axis0, ref)
    assert not clamped.any()
    np.testing.assert_allclose(joint, b, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(joint - a, axis=1), up, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(c - joint, axis=1), low, atol=1e-12)


def test_two_bone_limits() -> None:
    a, ref, axis0 = np.zeros((2, 3)), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    c = np.array([[0.9, 0.0, 0.0], [0.1, 0.0, 0.0]])  # out of reach; folded past 90 degrees
    up, low = np.array([0.3, 0.3]), np.array([0.25, 0.25])
    joint, clamped = two_bone(a, c, up, low, np.zeros(2), axis0, ref, flexion=(0.0, math.pi / 2))
    assert clamped.all()
    np.testing.assert_allclose(joint[0], [0.3, 0, 0], atol=1e-12)  # straight, the upper bone kept
    reach = math.hypot(0.3, 0.25)  # bent at the 90-degree limit
    angle = math.acos(float(joint[1] @ c[1]) / (0.3 * 0.1))
    assert angle == pytest.approx(math.acos(0.3 / reach)) and np.linalg.norm(joint[1]) == pytest.approx(0.3)


def test_fixed_lengths_are_kept_on_the_real_arm(vicon) -> None:
    holed = pick(vicon, ARM).copy()
    holed[200:260, 1] = np.nan
    medians = tuple(np.nanmedian(np.linalg.norm(np.diff(holed, axis=1), axis=2), axis=0))
    for lengths, chain in (((0.3, 0.27), Chain(*ARM, lengths=(0.3, 0.27))), (medians, Chain(*ARM, lengths="median"))):
        filled, report = fill_gaps(holed, FPS, ARM, Anatomy(chains=(chain,)))
        assert [(g.method, g.start, g.stop) for g in report.gaps] == [(TWO_BONE, 200, 260)]
        spans = np.linalg.norm(np.diff(filled[200:260], axis=1), axis=2)
        np.testing.assert_allclose(spans, np.broadcast_to(lengths, (60, 2)), atol=1e-9)


def test_rigid_partner_keeps_its_distance(vicon) -> None:
    """STYLu's real occlusions (29 frames), filled from the radial styloid and WRIST."""
    names = ("STYLr", "STYLu", "WRIST")
    points = pick(vicon, names)
    model = Anatomy(rigid=(("STYLu", "STYLr"), ("STYLu", "WRIST")))
    filled, report = fill_gaps(points, FPS, names, model, short_gap=0.0)
    assert report.frames(RIGID) == 29 and not np.isnan(filled).any()
    gone = np.isnan(points[:, 1, 0])
    for k, pair in ((0, ("STYLu", "STYLr")), (2, ("STYLu", "WRIST"))):
        seen = ~gone
        median = np.median(np.linalg.norm(points[seen, 1] - points[seen, k], axis=1))
        assert report.distances[pair] == pytest.approx(median)
    np.testing.assert_allclose(np.linalg.norm(filled[gone, 1] - filled[gone, 0], axis=1),
                               report.distances[("STYLu", "STYLr")], atol=1e-4)
    ours, _, methods = blank_and_fill(points, names, 1, 60, model)
    spline, _, _ = blank_and_fill(points, names, 1, 60, Anatomy())
    print(f"STYLu, 0.6 s windows: rigid {1000 * np.median(ours):.2f} mm, spline {1000 * np.median(spline):.2f} mm")
    assert set(methods) == {RIGID} and np.median(ours) < 0.5 * np.median(spline) and np.median(ours) < 0.005


def test_chain_from_std_human(tmp_path: Path) -> None:
    src = tmp_path / "b.mar"
    src.write_text("marionette 1\nuse std.human\n")
    program = compile_path(src, Diagnostics())
    assert program is not None
    body = next(b for b in program.bodies if b.name == "human")
    chain = Chain.from_body(body, "right_forearm", *ARM)
    assert chain.lengths == pytest.approx((0.3013, 0.2365))
    assert chain.flexion == pytest.approx((0.0, math.radians(145)))


# --- the whole file, reports, what cannot be filled --------------------------------------------------

def test_whole_file_is_filled_and_reported(vicon) -> None:
    points, names = vicon
    model = Anatomy(chains=(Chain(*ARM),), rigid=(("STYLu", "STYLr"), ("LARMl", "LARMm"), ("MEDH", "LATH"),
                                                  ("SCAP_CP", "SCAP_AA"), ("STERr", "STER"), ("STERl", "STER")))
    filled, report = fill_gaps(points, FPS, names, model)
    assert not np.isnan(filled).any() and not report.unfilled
    assert sum(g.frames for g in report.gaps) == 305 == int(np.isnan(points[..., 0]).sum())
    assert {g.method for g in report.gaps} == {HISTORY, RIGID}
    np.testing.assert_array_equal(filled[~np.isnan(points)], points[~np.isnan(points)])
    gap = next(g for g in report.gaps if g.point == "SCAP_CP" and g.frames == 71)
    assert (gap.start, gap.stop, gap.method) == (339, 410, RIGID) and "SCAP_AA" in gap.note
    assert report.summary().startswith(f"{len(report.gaps)} gaps: ")


def test_what_cannot_be_filled_stays_nan(vicon) -> None:
    points = pick(vicon, ARM).copy()
    points = np.concatenate([points, np.full((len(points), 1, 3), np.nan)], axis=1)
    names = (*ARM, "ghost")
    points[:15, 0] = np.nan  # the shoulder: hidden from the start, nothing to follow
    points[500:, 1] = np.nan  # the elbow: hidden to the end, but the chain can hold its swivel
    points[100:400, 2] = np.nan  # the wrist: longer than max_gap
    filled, report = fill_gaps(points, FPS, names, Anatomy(chains=(Chain(*ARM),)), max_gap=1.0)
    notes = {(g.point, g.method): g.note for g in report.gaps}
    assert notes[("ghost", UNFILLED)] == "never seen" and np.isnan(filled[:, 3]).all()
    assert "one side" in notes[("ACRO_tip", UNFILLED)] and np.isnan(filled[:15, 0]).all()
    assert "max_gap" in notes[("STYLr", UNFILLED)] and np.isnan(filled[100:400, 2]).all()
    assert (("EPICl", TWO_BONE) in notes) and not np.isnan(filled[500:, 1]).any()
    spans = np.linalg.norm(np.diff(filled[499:], axis=1), axis=2)
    np.testing.assert_allclose(spans, np.broadcast_to(spans[0], spans.shape), atol=1e-9)  # lengths held
    assert report.frames(UNFILLED) == 580 + 15 + 300
    with pytest.raises(KeyError, match="elbow"):
        fill_gaps(points, FPS, names, Anatomy(chains=(Chain("ACRO_tip", "elbow", "STYLr"),)))


# --- filters -----------------------------------------------------------------------------------------

def sine(hz: float, frames: int = 1000) -> np.ndarray:
    t = np.arange(frames) / FPS
    return np.broadcast_to(np.sin(2 * np.pi * hz * t)[:, None, None], (frames, 1, 3)).copy()


def test_offline_passes_slow_motion_without_lag() -> None:
    slow, fast = sine(1.0), sine(20.0)
    inner = slice(100, -100)
    assert np.abs(lowpass_offline(slow, FPS, 6.0) - slow)[inner].max() < 0.005  # a frame of lag would be 0.06
    assert np.abs(lowpass_offline(fast, FPS, 6.0))[inner].max() < 0.02


def test_offline_filters_runs_and_keeps_gaps() -> None:
    rng = np.random.default_rng(1)
    x = sine(2.0, 400) + rng.normal(scale=0.05, size=(400, 1, 3))
    short = slice(300, 300 + padding(FPS, 6.0) + 1)  # a run just too short to filter (10 frames)
    x[100:110] = x[195:300] = x[short.stop:short.stop + 5] = np.nan  # runs 0-99, 110-194, 300-309, 315-399
    y = lowpass_offline(x, FPS, 6.0)
    np.testing.assert_array_equal(np.isnan(y), np.isnan(x))
    np.testing.assert_array_equal(y[short], x[short])
    sos = signal.butter(2, 6.0, fs=FPS, output="sos")
    np.testing.assert_allclose(y[110:195], signal.sosfiltfilt(sos, x[110:195], axis=0), atol=1e-12)
    assert np.std(np.diff(y[:100], 2, axis=0)) < 0.2 * np.std(np.diff(x[:100], 2, axis=0))


def test_offline_on_the_real_file(vicon) -> None:
    points, _ = vicon
    smooth = lowpass_offline(points, FPS, 6.0)
    np.testing.assert_array_equal(np.isnan(smooth), np.isnan(points))
    change = np.linalg.norm(smooth - points, axis=2)
    assert np.nanmedian(change) < 0.0005
    assert np.nanstd(np.diff(smooth, 2, axis=0)) < np.nanstd(np.diff(points, 2, axis=0))


def test_causal_matches_scipy_and_lags_as_documented() -> None:
    live = CausalLowpass(1, FPS, 6.0)
    x = sine(0.5, 1000)
    y = np.stack([live.step(f) for f in x])
    sos = signal.butter(2, 6.0, fs=FPS, output="sos")
    zi = signal.sosfilt_zi(sos)[:, :, None, None] * x[0][None, None]
    np.testing.assert_allclose(y, signal.sosfilt(sos, x, axis=0, zi=zi)[0], atol=1e-12)
    t = np.arange(200, 1000)  # settled: fit the output's phase, convert it to frames
    fit = np.linalg.lstsq(np.stack([np.sin(np.pi * t / FPS), np.cos(np.pi * t / FPS)], 1), y[t, 0, 0], rcond=None)[0]
    lag = -math.atan2(fit[1], fit[0]) / (np.pi / FPS)
    assert live.latency_frames == pytest.approx(3.7, abs=0.1) and lag == pytest.approx(live.latency_frames, abs=0.1)
    fast = CausalLowpass(1, FPS, 6.0)
    assert np.abs(np.stack([fast.step(f) for f in sine(20.0, 400)])[100:]).max() < 0.12


def test_causal_holds_state_through_a_gap_and_restarts_after_a_long_one() -> None:
    rng = np.random.default_rng(2)
    x = rng.normal(size=(60, 2, 3))
    holed = x.copy()
    holed[20, 0] = np.nan
    holed[30:45, 1] = np.nan
    live, skipping = CausalLowpass(2, FPS, 6.0, reset_after=10), CausalLowpass(1, FPS, 6.0)
    out = np.stack([live.step(f) for f in holed])
    ref = np.stack([skipping.step(f) for f in np.delete(x[:, :1], 20, axis=0)])
    np.testing.assert_array_equal(np.isnan(out), np.isnan(holed))
    np.testing.assert_allclose(out[21:, 0], ref[20:, 0], atol=1e-12)  # as if the sample never came
    np.testing.assert_allclose(out[45, 1], x[45, 1], atol=1e-12)  # restarted at its steady state
    with pytest.raises(ValueError, match="frame must be"):
        live.step(np.zeros((3, 3)))


def test_midpoints() -> None:
    a, b = np.array([[0.0, 0, 0], [np.nan, 0, 0]]), np.array([[2.0, 2, 2], [1.0, 1, 1]])
    np.testing.assert_array_equal(midpoint(a, b)[0], [1, 1, 1])
    assert np.isnan(midpoint(a, b)[1]).all()
    points, names = with_midpoints(np.stack([a, b], 1), ("left_hip", "right_hip"),
                                   {"center_hip": ("left_hip", "right_hip")})
    assert names == ("left_hip", "right_hip", "center_hip") and points.shape == (2, 3, 3)
    with pytest.raises(KeyError):
        with_midpoints(points, names, {"center_shoulder": ("left_shoulder", "right_shoulder")})


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
