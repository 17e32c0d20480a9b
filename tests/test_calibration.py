"""Cameras, calibration and triangulation (issue 5): the simulated rig is filmed through its own lens
non-linearity and sensor noise, calibrated from a grid of known lights, and checked against the truth."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from marionette_lang.tracking.optics.calibrate import (
    CalibrationError,
    build_lut,
    calibrate,
    correct,
    decompose,
    dlt,
    grid_lights,
)
from marionette_lang.tracking.optics.camera import (
    MISSING,
    SENSOR_MAX,
    Camera,
    Rig,
    RigError,
    default_rig,
    dequantize,
    from_json,
    load_rig,
    quantize,
    save_rig,
    to_json,
)
from marionette_lang.tracking.optics.triangulate import reconstruct, triangulate

NOISE = 0.3  # sensor units per axis, before 12-bit quantization adds its own 0.29
TRUTH = default_rig()
NAMES = [c.name for c in TRUTH.cameras]


def observe(points: np.ndarray, rng: np.random.Generator, rig: Rig = TRUTH) -> np.ndarray:
    """What the photodiodes report: the spot plus noise, as 12-bit codes, back in sensor units."""
    uv = rig.project(points)
    return dequantize(quantize(uv + rng.normal(0.0, NOISE, uv.shape)))


def pinhole(camera: Camera, points: np.ndarray) -> np.ndarray:
    """Ideal spots through the 3x4 projection alone: what a perfect correction yields."""
    h = np.concatenate([points, np.ones((*points.shape[:-1], 1))], -1) @ camera.P.T
    return h[..., :2] / h[..., 2:]


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(a @ b.T) - 1) / 2, -1.0, 1.0))))


@pytest.fixture(scope="module")
def calibrated() -> tuple[Rig, object]:
    grid = grid_lights()
    return calibrate(grid, observe(grid, np.random.default_rng(11)), names=NAMES)


@pytest.fixture(scope="module")
def held_out(calibrated: tuple[Rig, object]) -> tuple[np.ndarray, np.ndarray]:
    """Lights calibration never saw, between its boards and off its lattice: true and triangulated."""
    rig, _ = calibrated
    lights = grid_lights(depths=(-0.75, -0.25, 0.25, 0.75), offset=(0.1, 0.1))
    return lights, reconstruct(rig, observe(lights, np.random.default_rng(12))).points


# --- the camera model ------------------------------------------------------------------------------


def test_project_keeps_frames_and_points_and_blanks_what_no_spot_would_show() -> None:
    cam = TRUTH.cameras[0]
    pts = np.random.default_rng(0).uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], (4, 7, 3))
    uv = cam.project(pts)
    assert uv.shape == (4, 7, 2) and np.isfinite(uv).all()
    assert ((uv >= 0) & (uv <= SENSOR_MAX)).all()
    forward = cam.R[2]
    behind = np.array(cam.position) - 2.0 * forward  # on the optical axis, behind the lens
    aside = np.array(cam.position) + 2.0 * cam.R[0]  # level with the lens
    assert cam.project(behind, visible_only=False)[0] == pytest.approx(cam.principal[0])  # the formula alone
    assert np.isnan(cam.project(np.stack([behind, aside]))).all()
    # A strong barrel lens: the radial polynomial turns back, folding a point 63 degrees off the axis onto
    # the sensor unless the radius limit blanks it.
    barrel = replace(cam, distortion=(-0.3, 0.0, 0.0, 0.0))
    far_off = np.array(cam.position) + forward + 2.0 * cam.R[0]
    folded = barrel.project(far_off, visible_only=False)
    assert 0 <= folded[0] <= SENSOR_MAX and 0 <= folded[1] <= SENSOR_MAX
    assert barrel.radius_limit == pytest.approx(np.sqrt(1 / 0.9)) and np.isnan(barrel.project(far_off)).all()
    assert cam.radius_limit == float("inf")  # the default rig's lenses never turn back


def test_undistort_inverts_the_lens_and_quantize_keeps_twelve_bits() -> None:
    cam = TRUTH.cameras[1]
    pts = np.random.default_rng(1).uniform([-1.0, -1.5, 0.0], [1.0, 1.5, 2.2], (500, 3))
    uv = cam.project(pts)
    seen = np.isfinite(uv).all(-1)
    assert seen.mean() > 0.8
    np.testing.assert_allclose(cam.undistort(uv[seen]), pinhole(cam, pts[seen]), atol=1e-6)
    codes = quantize(np.array([[0.2, 4095.4], [-0.6, 10.0], [np.nan, 5.0], [2047.5, 4095.6]]))
    assert quantize(np.array([2047.5, 2047.49])).tolist() == [2048, 2047]
    assert codes.dtype == np.int16
    assert codes.tolist() == [[0, 4095]] + [[MISSING, MISSING]] * 3  # a spot is seen whole or not at all
    back = dequantize(codes)
    assert back[0].tolist() == [0.0, 4095.0] and np.isnan(back[1:]).all()


def test_decompose_recovers_a_camera_from_its_exact_projection() -> None:
    for cam in TRUTH.cameras:
        got = decompose(cam.name, cam.P * -3.7)  # any scale and sign
        assert got.focal == pytest.approx(cam.focal, rel=1e-9)
        np.testing.assert_allclose(got.principal, cam.principal, atol=1e-6)
        np.testing.assert_allclose(got.R, cam.R, atol=1e-9)
        np.testing.assert_allclose(got.position, cam.position, atol=1e-9)
        pts = grid_lights()[::7]
        p = dlt(pts, pinhole(cam, pts))
        np.testing.assert_allclose(p / p[2, 3], cam.P / cam.P[2, 3], rtol=1e-6, atol=1e-9)


# --- calibration ----------------------------------------------------------------------------------


def test_calibration_reprojects_to_the_sensor_noise(calibrated: tuple[Rig, object]) -> None:
    rig, report = calibrated
    print("\n" + report.text())  # type: ignore[attr-defined]
    for cam in report.cameras:  # type: ignore[attr-defined]
        assert cam.lights > 800
        # Noise plus quantization is 0.42 per axis: far below means overfitting, above means a poor model.
        assert 0.35 < cam.rms <= 0.5
        assert cam.dlt_rms > 3 * cam.rms  # the DLT cannot see the non-linearity; the refinement can
        assert cam.max_error < 2.5
    assert rig.rms == tuple(c.rms for c in report.cameras)  # type: ignore[attr-defined]


def test_calibration_recovers_the_cameras(calibrated: tuple[Rig, object]) -> None:
    rig, _ = calibrated
    for got, true in zip(rig.cameras, TRUTH.cameras, strict=True):
        assert got.name == true.name
        assert np.linalg.norm(np.subtract(got.position, true.position)) < 0.002  # metres
        assert angle_between(got.R, true.R) < 0.05  # degrees
        assert got.focal == pytest.approx(true.focal, rel=2e-3)
        assert np.abs(np.subtract(got.principal, true.principal)).max() < 3.0
        assert np.abs(np.subtract(got.distortion[:2], true.distortion[:2])).max() < 0.005


def test_held_out_lights_triangulate_within_a_millimetre_worse_in_depth(
        calibrated: tuple[Rig, object], held_out: tuple[np.ndarray, np.ndarray]) -> None:
    rig, _ = calibrated
    lights, got = held_out
    ok = np.isfinite(got).all(-1)
    assert ok.mean() > 0.8
    error = got[ok] - lights[ok]
    axis = rig.depth_axis
    depth = error @ axis
    across = error - depth[:, None] * axis
    total_rms = np.sqrt((error**2).sum(-1).mean())
    depth_rms = np.sqrt((depth**2).mean())
    across_rms = np.sqrt((across**2).sum(-1).mean())  # both lateral directions together
    print(f"\nheld-out lights {ok.sum()}: RMS {1000 * total_rms:.3f} mm, depth {1000 * depth_rms:.3f} mm, "
          f"across {1000 * across_rms:.3f} mm")
    assert total_rms < 0.001
    assert depth_rms > 1.3 * across_rms
    np.testing.assert_allclose(axis, TRUTH.depth_axis, atol=1e-3)


def test_the_lookup_table_is_what_makes_it_accurate(calibrated: tuple[Rig, object],
                                                     held_out: tuple[np.ndarray, np.ndarray]) -> None:
    rig, _ = calibrated
    lights, _ = held_out
    raw = observe(lights, np.random.default_rng(12))
    uncorrected = triangulate(rig, raw).points
    ok = np.isfinite(uncorrected).all(-1)
    assert np.sqrt(((uncorrected[ok] - lights[ok]) ** 2).sum(-1).mean()) > 0.005


def test_the_lookup_table_matches_the_exact_correction(calibrated: tuple[Rig, object]) -> None:
    spots = np.random.default_rng(4).uniform(0, SENSOR_MAX, (20_000, 2))
    for cam in TRUTH.cameras:
        lut = build_lut(cam)
        assert lut.du.shape == (65, 65) and np.abs(lut.du).max() > 50  # it corrects something real
        gap = np.sqrt(((correct(lut, spots) - cam.undistort(spots)) ** 2).sum(-1))
        assert gap.max() < 0.1  # a quarter of the sensor noise at worst
        coarse = build_lut(cam, 9)
        assert np.sqrt(((correct(coarse, spots) - cam.undistort(spots)) ** 2).sum(-1)).max() > 0.5
    rig, report = calibrated
    assert all(0 < c.lut_error < 0.1 for c in report.cameras)  # type: ignore[attr-defined]
    # The calibrated table corrects spots to where the true pinhole puts them, where the grid reached.
    pts = grid_lights(depths=(-0.5, 0.5), offset=(0.05, 0.05))
    for true, lut, cam in zip(TRUTH.cameras, rig.luts, rig.cameras, strict=True):
        uv = true.project(pts)
        seen = np.isfinite(uv).all(-1)
        np.testing.assert_allclose(correct(lut, uv[seen]), pinhole(cam, pts[seen]), atol=0.5)
    frames = correct(rig.luts[0], np.full((3, 5, 2), np.nan))
    assert frames.shape == (3, 5, 2) and np.isnan(frames).all()


def test_a_static_grid_over_many_frames_averages_its_noise() -> None:
    grid = grid_lights(depths=(-1.0, 0.0, 1.0))
    rng = np.random.default_rng(5)
    frames = np.stack([observe(grid, rng) for _ in range(16)], 1)  # (C, F, N, 2)
    rig, report = calibrate(grid, frames, names=NAMES)
    assert all(c.rms < 0.2 for c in report.cameras)
    assert np.linalg.norm(np.subtract(rig.cameras[0].position, TRUTH.cameras[0].position)) < 0.001


def test_calibration_refuses_what_it_cannot_solve() -> None:
    grid = grid_lights()
    uv = TRUTH.project(grid)
    with pytest.raises(CalibrationError, match="needs at least"):
        calibrate(grid[:8], uv[:, :8], names=NAMES)
    flat = grid_lights(depths=(0.0,))
    with pytest.raises(CalibrationError, match="one plane"):
        calibrate(flat, TRUTH.project(flat), names=NAMES)
    with pytest.raises(CalibrationError):
        calibrate(grid, uv[:, :10], names=NAMES)


# --- rig.json -------------------------------------------------------------------------------------


def test_rig_json_round_trips_exactly(calibrated: tuple[Rig, object], tmp_path: Path) -> None:
    rig, _ = calibrated
    text = to_json(rig)
    assert to_json(rig) == text
    doc = json.loads(text)
    assert list(doc) == ["format", "version", "sensor_max", "cameras"]
    assert list(doc["cameras"][0]) == ["name", "focal", "principal", "rotation", "position", "distortion", "rms", "lut"]
    save_rig(tmp_path / "rig.json", rig)
    back = load_rig(tmp_path / "rig.json")
    assert (tmp_path / "rig.json").read_text() == text == to_json(back)
    assert back.cameras == rig.cameras and back.rms == rig.rms
    for a, b in zip(back.luts, rig.luts, strict=True):
        assert np.array_equal(a.du, b.du) and np.array_equal(a.dv, b.dv)
    assert len(text.splitlines()) < 400  # one line per table row keeps it diffable
    plain = from_json(to_json(TRUTH))
    assert plain.cameras == TRUTH.cameras and plain.luts == ()


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d.update(format="other"), "not a rig file"),
    (lambda d: d.update(version=2), "version 2"),
    (lambda d: d["cameras"][0].update(focal=-1.0), "positive focal"),
    (lambda d: d["cameras"][0].update(rotation=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "rotation"),
    (lambda d: d["cameras"][1].update(name="left"), "distinct names"),
    (lambda d: d["cameras"][0]["lut"].update(nodes=64), "64 x 64"),
    (lambda d: d["cameras"][1].pop("lut"), "every camera or for none"),
])
def test_broken_rig_files_are_refused(calibrated: tuple[Rig, object], edit, message: str) -> None:
    doc = json.loads(to_json(calibrated[0]))
    edit(doc)
    with pytest.raises(RigError, match=message):
        from_json(json.dumps(doc), "bad.json")
    with pytest.raises(RigError, match="not JSON"):
        from_json("{", "bad.json")


# --- triangulation --------------------------------------------------------------------------------


def test_exact_spots_triangulate_exactly_from_two_or_three_cameras() -> None:
    third = Camera.looking_at("top", (0.5, 0.0, 4.5), (0.0, 0.0, 1.0), 3000.0)
    rig = Rig((*TRUTH.cameras, third))
    pts = np.random.default_rng(6).uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 1.8], (50, 30, 3))
    uv = np.stack([pinhole(c, pts) for c in rig.cameras])
    uv[2, ::2] = np.nan  # the top camera misses every other frame
    uv[0, 1::4, :5] = np.nan  # and the left one some LEDs in others
    got = triangulate(rig, uv)
    assert got.points.shape == (50, 30, 3) and got.residual.shape == (50, 30)
    np.testing.assert_allclose(got.points, pts, atol=1e-9)
    assert np.nanmax(got.residual) < 1e-6
    assert set(np.unique(got.views)) == {2, 3}
    moved = triangulate(rig, np.moveaxis(uv, 0, 1), axis=1)  # the protocol's frame-first layout
    np.testing.assert_array_equal(moved.points, got.points)


def test_what_two_cameras_do_not_agree_on_is_nan_not_garbage() -> None:
    left, right = TRUTH.cameras
    pts = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 1.5], [6.0, 0.0, 1.8], [0.0, 0.0, 1.2], [0.1, 0.1, 1.0]])
    uv = np.stack([pinhole(left, pts), pinhole(right, pts)])
    uv[1, 1] = np.nan  # seen by one camera only
    # pts[2] lies behind both cameras: the projection formula still gives spots, whose rays meet behind.
    # For pts[3] the right camera reports the direction of the left one's ray: the rays are parallel.
    uv[1, 3] = pinhole(right, np.array(right.position) + (pts[3] - np.array(left.position)))
    uv[:, 4] = np.nan  # seen by none
    got = triangulate(TRUTH, uv)
    np.testing.assert_allclose(got.points[0], pts[0], atol=1e-9)
    assert np.isnan(got.points[1:]).all() and np.isnan(got.residual[1:]).all()
    assert got.views.tolist() == [2, 1, 2, 2, 0]
    assert np.isnan(TRUTH.project(pts[2])).all()  # and a simulated camera reports no spot at all


def test_a_mismatched_spot_shows_in_the_residual() -> None:
    pts = np.random.default_rng(7).uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 1.8], (200, 3))
    uv = np.stack([pinhole(c, pts) for c in TRUTH.cameras])
    uv[1, :20, 1] += 15.0  # vertical misreads move the spot off its epipolar line
    got = triangulate(TRUTH, uv)
    assert (got.residual[:20] > 3.0).all() and (got.residual[20:] < 1e-6).all()


def test_the_gauss_newton_step_lands_on_the_optimal_point() -> None:
    """With one camera much nearer than the other the midpoint is off the point that best explains the
    spots; one step gets there, checked against a full least-squares solve of every point."""
    near = Camera.looking_at("near", (1.0, -1.2, 1.2), (0.0, 0.0, 1.0), 3000.0)
    rig = Rig((TRUTH.cameras[1], near))
    rng = np.random.default_rng(8)
    pts = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5], (40, 3))
    uv = np.stack([pinhole(c, pts) for c in rig.cameras]) + rng.normal(0, 0.5, (2, 40, 2))
    refined, midpoint = triangulate(rig, uv), triangulate(rig, uv, refine=False)
    best = np.array([least_squares(lambda x, k=k: np.concatenate([pinhole(c, x) - uv[i, k] for i, c in
                                                                   enumerate(rig.cameras)]),
                                   midpoint.points[k], xtol=1e-14, ftol=1e-14).x for k in range(len(pts))])
    off_midpoint = np.linalg.norm(midpoint.points - best, axis=-1)
    off_refined = np.linalg.norm(refined.points - best, axis=-1)
    assert np.median(off_midpoint) > 20e-6 and (off_refined < 0.01 * off_midpoint).all()
    assert (refined.residual <= midpoint.residual + 1e-12).all()


def test_reconstruct_needs_a_calibrated_rig() -> None:
    with pytest.raises(ValueError, match="calibrate it first"):
        reconstruct(TRUTH, np.zeros((2, 1, 2)))
    with pytest.raises(ValueError, match="cameras"):
        triangulate(TRUTH, np.zeros((3, 1, 2)))


def test_throughput(calibrated: tuple[Rig, object], capsys: pytest.CaptureFixture[str]) -> None:
    """Printed, not asserted: 30 LEDs x 2 cameras x 100,000 frames, correction and triangulation. CPU
    time is printed beside wall time, which other work on a shared machine inflates."""
    rig, _ = calibrated
    rng = np.random.default_rng(9)
    frames = 100_000
    pts = rng.uniform([-0.8, -0.8, 0.1], [0.8, 0.8, 1.9], (frames, 30, 3))
    spots = observe(pts, rng)
    wall, cpu = time.perf_counter(), time.process_time()
    got = reconstruct(rig, spots)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    one = spots[:, :1]
    reconstruct(rig, one)
    live = time.perf_counter()
    for _ in range(100):
        reconstruct(rig, one)
    live = (time.perf_counter() - live) / 100
    ok = np.isfinite(got.points).all(-1)
    assert ok.mean() > 0.99
    rms = np.sqrt(((got.points[ok] - pts[ok]) ** 2).sum(-1).mean())
    with capsys.disabled():
        print(f"\ntriangulation: {frames:,} frames x 30 LEDs x 2 cameras in {wall:.2f} s wall, {cpu:.2f} s CPU = "
              f"{frames / wall:,.0f} body-frames/s ({frames / cpu:,.0f} per CPU second); one live frame "
              f"{1000 * live:.2f} ms (120 Hz allows 8.3 ms); RMS {1000 * rms:.3f} mm")


def test_calibrate_command_recovers_the_simulated_rig(tmp_path) -> None:
    """simulate --grid's frames in a recorded take -> `marionette calibrate` -> rig.json: the
    cameras come back where the simulator put them, within the report's reprojection bound."""
    from marionette_lang.cli import main
    from marionette_lang.tracking.optics.camera import default_rig, load_rig
    from marionette_lang.tracking.simulator.simulate import grid_frames
    from marionette_lang.tracking.wire.mtake import MtakeWriter

    data, _ = grid_frames(noise=0.3, seed=4, cycles=4)
    with MtakeWriter(tmp_path / "grid.mtake", {"port": "test"}) as writer:
        writer.write_frames(data)
    out = tmp_path / "rig.json"
    assert main(["calibrate", str(tmp_path / "grid.mtake"), "-o", str(out)]) == 0
    rig, truth = load_rig(out), default_rig()
    assert [c.name for c in rig.cameras] == [c.name for c in truth.cameras]
    for got, want in zip(rig.cameras, truth.cameras, strict=True):
        assert np.linalg.norm(np.asarray(got.position) - np.asarray(want.position)) < 0.005  # metres
    assert all(r < 0.5 for r in rig.rms)
