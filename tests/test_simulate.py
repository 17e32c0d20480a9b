"""The tracker simulator: LEDs on the body, visibility, the stream through real ports, its accuracy."""

from __future__ import annotations

import argparse
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import serial

from marionette_lang.commands import simulate
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import LedGroup, Scene, Tracker
from marionette_lang.runtime.evaluate import joint_of_segment
from marionette_lang.runtime.skeleton import Skeleton, skeleton
from marionette_lang.tracking.optics.calibrate import build_lut, grid_lights
from marionette_lang.tracking.optics.camera import MISSING, Rig, default_rig, dequantize
from marionette_lang.tracking.optics.triangulate import reconstruct
from marionette_lang.tracking.simulator.leds import (
    HUMAN_SEGMENTS,
    Garment,
    facing,
    garment,
    led_positions,
    occluded,
    segment_distance,
    segment_ends,
)
from marionette_lang.tracking.simulator.simulate import (
    encode_stream,
    grid_frames,
    simulate_frames,
    tick_times,
    write_paced,
)
from marionette_lang.tracking.solving.groups import layout, world_offsets
from marionette_lang.tracking.wire.decode import Decoder, decode_all
from marionette_lang.tracking.wire.protocol import MAX_SAMPLES, Frame, encode_frame

SOURCE = """marionette 1
use std.human
scene w {
  fps 30
  figure ann : female_50 {
    at -1m 0m 0m
    walk { step 70cm speed 1.0m/s steps 4 timing even }
  }
  figure still : female_50 {}
}
"""


@pytest.fixture(scope="module")
def source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("sim") / "walk.mar"
    path.write_text(SOURCE)
    return path


@pytest.fixture(scope="module")
def scene(source: Path) -> Scene:
    diags = Diagnostics()
    program = compile_path(source, diags)
    assert program is not None and not diags.has_errors, [diags.render(d) for d in diags.items]
    return program.scene("w")


@pytest.fixture(scope="module")
def walk(scene: Scene) -> tuple[bytes, object]:
    return simulate_frames(scene, "ann", 120.0, 0.3, True, 0.0, seed=7, seconds=2.0)


def test_group_means_are_their_segments_distal_joints(scene: Scene, walk: tuple) -> None:
    _, truth = walk
    body = scene.figures[0].body
    skel = skeleton(body)
    wear = garment(body)
    names = [body.segments[s].name for s in wear.groups]
    assert names == list(HUMAN_SEGMENTS) and names[-3:] == ["spine_lumbar", "spine_thoracic", "center_hip"]
    assert wear.size == len(truth.led_segment) == 60 <= MAX_SAMPLES
    for g, seg in enumerate(wear.groups):
        # the distal joint is any joint whose parent is the segment's joint (a child segment or the end joint)
        child = int(np.flatnonzero(skel.parents == joint_of_segment(skel)[seg])[0])
        mean = truth.leds[:, wear.group == g].mean(1)
        assert np.abs(mean - truth.joints[:, child]).max() < 1e-9, body.segments[seg].name
        radius = np.linalg.norm(truth.leds[:, wear.group == g] - mean[:, None], axis=-1)
        assert np.allclose(radius, body.segments[seg].radius)


def test_led_layout_is_the_one_tracking_groups_assumes(scene: Scene) -> None:
    # the k-th of n LEDs sits at 2 pi k / n from its segment's local +x in every group (no alternation),
    # so a tracker binding the garment's groups in id order turns them back into the same offsets
    figure = scene.figures[0]
    body = figure.body
    wear = garment(body)
    assert np.allclose(wear.angle, np.tile(2 * np.pi * np.arange(3) / 3, len(wear.groups)))
    suit = Tracker("suit", "human", "", "", None, None,
                   tuple(LedGroup(tuple(np.flatnonzero(wear.group == g).tolist()), int(seg), scene.span)
                         for g, seg in enumerate(wear.groups)), (), scene.span)
    bound = layout(suit, body)
    assert np.array_equal(bound.ids, np.arange(wear.size)) and np.array_equal(bound.segments, wear.groups)
    world = _world(scene, figure, np.array([0.0, 20.0, 45.0]))
    skel = skeleton(body)
    turns = world[:, skel.segment_joints[np.argsort(skel.segment_of[skel.segment_joints])], :3, :3]
    points, _ = led_positions(body, world, wear)
    offsets = points - segment_ends(body, world)[1][:, wear.segment]
    assert np.abs(offsets - world_offsets(turns, bound)).max() < 1e-12


def test_radiation_cone_is_120_degrees() -> None:
    eyes = np.array([[10.0, 0.0, 0.0]])
    angles = np.radians([0.0, 59.0, 61.0, 120.0, 180.0])
    normals = np.stack([np.cos(angles), np.sin(angles), 0 * angles], -1)[None]
    seen = facing(np.zeros((1, 5, 3)), normals, eyes)
    assert seen.tolist() == [[[True, True, False, False, False]]]


def test_segment_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    p0, p1, q0, q1 = (rng.normal(size=(200, 3)) for _ in range(4))
    q1[:20] = q0[:20]  # zero-length segments are points
    s = np.linspace(0, 1, 401)
    dense = np.linalg.norm((p0[:, None, None] + (p1 - p0)[:, None, None] * s[:, None, None])
                           - (q0[:, None, None] + (q1 - q0)[:, None, None] * s[None, :, None]), axis=-1).min((1, 2))
    exact = segment_distance(p0, p1, q0, q1)
    assert np.all(exact <= dense + 1e-12) and np.abs(exact - dense).max() < 5e-3


def test_a_point_behind_the_torso_is_hidden_from_one_camera_only(scene: Scene) -> None:
    still = scene.figures[1]
    _, truth = simulate_frames(scene, still, 120.0, 0.0, True, 0.0, seconds=1 / 120)
    body = still.body
    thorax = body.index("spine_thoracic")
    world = _world(scene, still)
    centre = truth.joints[0, joint_of_segment(skeleton(body))[thorax]] + np.array([0.0, 0.0, 0.1])
    eyes = np.array([c.position for c in default_rig().cameras])
    away = (centre - eyes[0]) / np.linalg.norm(centre - eyes[0])
    point = (centre + 0.3 * away)[None, None]  # 30 cm behind the chest as the left camera sees it
    wear = Garment(np.array([body.index("head")]), np.array([body.index("head")]), np.array([0]), np.array([0.0]))
    assert occluded(body, world, point, eyes, wear)[:, 0, 0].tolist() == [True, False]
    assert occluded(body, world, (centre + np.array([1.0, 0, 0]))[None, None], eyes, wear)[:, 0, 0].tolist() == [
        False, False]


def _world(scene: Scene, figure: object, frames: np.ndarray | None = None) -> np.ndarray:
    """(F, J, 4, 4) world transforms of a figure at scene frames (default: frame 0), as the simulator builds them."""
    from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
    from marionette_lang.runtime.inbetween import sample_figure

    skel = skeleton(figure.body)  # type: ignore[attr-defined]
    angles, root = sample_figure(figure, np.array([0.0]) if frames is None else frames)  # type: ignore[arg-type]
    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root),
                            placement_matrix(figure.at, figure.facing))  # type: ignore[attr-defined]


def test_every_led_is_seen_without_occlusion_and_fewer_with_it(scene: Scene, walk: tuple) -> None:
    _, hidden = walk
    _, bare = simulate_frames(scene, "ann", 120.0, 0.3, False, 0.0, seed=7, seconds=2.0)
    # the ideal garment: every LED reaches both cameras in every frame, and every sample is sent seen
    assert bare.visible.all() and (bare.codes[..., 0] != MISSING).all()
    # with occlusion, far fewer: only LEDs inside their cone, and of those not all (the body hides some)
    figure = scene.figures[0]
    world = _world(scene, figure, tick_times(scene, 120.0, 2.0))
    points, normals = led_positions(figure.body, world)
    assert np.array_equal(points, hidden.leds)
    cone = facing(points, normals, np.array([c.position for c in default_rig().cameras]))
    assert not (hidden.visible & ~cone).any()
    assert 0.05 < (cone & ~hidden.visible).sum() / cone.sum() < 0.3
    assert 0.15 < hidden.visible.mean() < 0.5
    assert np.array_equal(hidden.codes[..., 0] != MISSING, hidden.visible)


def test_stream_encoder_matches_encode_frame() -> None:
    rng = np.random.default_rng(1)
    codes = rng.integers(0, 4096, (2, 5, 30, 2)).astype(np.int16)
    codes[rng.random((2, 5, 30)) < 0.3] = MISSING
    frames = [Frame.from_codes(k, 1000 * k + 7, codes[:, k]) for k in range(5)]
    assert encode_stream(np.arange(5), 1000 * np.arange(5) + 7, codes) == b"".join(map(encode_frame, frames))


def test_walk_through_a_pseudo_terminal_at_120hz(walk: tuple) -> None:
    data, truth = walk
    master, slave = os.openpty()
    received = bytearray()

    def drain() -> None:
        while len(received) < len(data):
            received.extend(os.read(master, 65536))

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        with serial.serial_for_url(os.ttyname(slave), baudrate=921_600) as port:
            start = time.monotonic()
            write_paced(port, data, 120.0)
            elapsed = time.monotonic() - start
            reader.join(10)
    finally:
        os.close(slave)
        os.close(master)
    assert elapsed > 239 / 120 - 0.05  # paced: the last frame cannot leave before 1.99 s (a busy machine: later)
    decoder = Decoder()
    frames = decoder.feed(bytes(received)) + decoder.close()
    assert decoder.pop_events() == [] and len(frames) == 240 == len(truth.time)
    assert [f.number for f in frames] == list(range(240))
    assert frames[120].time_us == 1_000_000


def test_loop_url_carries_the_stream(walk: tuple) -> None:
    data, _ = walk
    back = bytearray()
    with serial.serial_for_url("loop://", baudrate=921_600, timeout=0.2) as port:
        # loop:// holds 4 kB: a writer blocks until someone reads, as on a real line. The reader keeps
        # reading until everything is in (or 30 s pass), so a busy machine cannot cut the stream short.
        def read_all() -> None:
            deadline = time.monotonic() + 30.0
            while len(back) < len(data) and time.monotonic() < deadline:
                back.extend(port.read(len(data) - len(back)))

        reader = threading.Thread(target=read_all, daemon=True)
        reader.start()
        write_paced(port, data, 120.0, pace=False)
        reader.join(35)
    batch, events = decode_all(back)
    assert events == [] and len(batch) == 240 and bytes(back) == data


def test_triangulated_spots_match_truth_within_2mm(walk: tuple) -> None:
    data, truth = walk
    rig = default_rig()
    calibrated = Rig(rig.cameras, tuple(build_lut(c) for c in rig.cameras), (0.0, 0.0))
    batch, _ = decode_all(data)
    spots = dequantize(batch.codes()[:, :, :len(truth.led_segment)])  # (F, C, N, 2)
    result = reconstruct(calibrated, spots, axis=1)
    both = truth.visible.all(0)
    assert both.mean() > 0.1 and np.isfinite(result.points[both]).all()
    assert not np.isfinite(result.points[~both]).any(-1).any()
    rms = np.sqrt(((result.points[both] - truth.leds[both]) ** 2).sum(-1).mean())
    assert rms < 2e-3, rms


def test_same_seed_same_bytes(scene: Scene, walk: tuple) -> None:
    again, _ = simulate_frames(scene, "ann", 120.0, 0.3, True, 0.0, seed=7, seconds=2.0)
    other, _ = simulate_frames(scene, "ann", 120.0, 0.3, True, 0.0, seed=8, seconds=2.0)
    assert again == walk[0] and other != walk[0]


def test_dropout_loses_that_share_of_samples(scene: Scene) -> None:
    _, clean = simulate_frames(scene, "ann", 60.0, 0.3, False, 0.0, seconds=2.0)
    _, lossy = simulate_frames(scene, "ann", 60.0, 0.3, False, 0.1, seconds=2.0)
    seen = clean.codes[..., 0] != MISSING
    lost = seen & (lossy.codes[..., 0] == MISSING)
    assert 0.07 < lost.sum() / seen.sum() < 0.13


def test_grid_batches_of_128_lights(walk: tuple) -> None:
    data, truth = grid_frames(noise=0.0, cycles=2)
    lights = grid_lights()
    batch, events = decode_all(data)
    per_cycle = -(-len(lights) // MAX_SAMPLES)
    assert events == [] and len(batch) == 2 * per_cycle
    codes = batch.codes()
    expect = np.floor(default_rig().project(lights) + 0.5)  # (C, N, 2), noise-free
    for k in (0, 3, per_cycle - 1):
        ids = np.arange(k * MAX_SAMPLES, min((k + 1) * MAX_SAMPLES, len(lights)))
        got = codes[per_cycle + k][:, :len(ids)]
        seen = got[..., 0] != MISSING
        assert seen.mean() > 0.5 and np.array_equal(got[seen], expect[:, ids][seen])
    assert np.array_equal(truth.leds[0], lights)


def _cli(tmp_path: Path, *extra: str) -> tuple[int, bytes]:
    parser = argparse.ArgumentParser()
    simulate.arguments(parser.add_subparsers().add_parser(simulate.NAME))
    master, slave = os.openpty()
    received = bytearray()
    done = threading.Event()

    def drain() -> None:
        os.set_blocking(master, False)
        while not done.is_set():
            try:
                received.extend(os.read(master, 65536))
            except BlockingIOError:
                time.sleep(0.002)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        args = parser.parse_args(["simulate", *extra, "--port", os.ttyname(slave), "--fast",
                                  "--truth", str(tmp_path / "truth.npz")])
        code = simulate.run(args)
        time.sleep(0.3)
    finally:
        done.set()
        reader.join(2)
        os.close(slave)
        os.close(master)
    return code, bytes(received)


def test_cli_writes_the_stream_and_the_truth(tmp_path: Path, source: Path) -> None:
    code, received = _cli(tmp_path, str(source), "--scene", "w", "--figure", "ann", "--rate", "60Hz",
                          "--occlusion", "--dropout", "1%")
    assert code == 0
    batch, events = decode_all(received)
    truth = np.load(tmp_path / "truth.npz")
    assert events == [] and len(batch) == len(truth["time"]) > 100
    assert truth["joints"].shape[:2] == (len(batch), len(truth["joint_paths"]))
    assert truth["angles"].shape == (len(batch), len(truth["segments"]), 3)
    assert truth["leds"].shape == (len(batch), len(truth["led_segment"]), 3)
    assert truth["led_ids"].tolist() == list(range(len(truth["led_segment"])))  # the built-in garment


def test_cli_grid(tmp_path: Path) -> None:
    code, received = _cli(tmp_path, "--grid", "--cycles", "1")
    batch, events = decode_all(received)
    assert code == 0 and events == [] and len(batch) == -(-len(grid_lights()) // MAX_SAMPLES)
    assert np.array_equal(np.load(tmp_path / "truth.npz")["leds"][0], grid_lights())


CRANE = """marionette 1
use std.human

class crane {
  segment base  parent root length 0cm radius 6cm
  segment mast  parent base length 80cm radius 4cm limit x -90deg..90deg limit y -90deg..90deg
  segment boom  parent mast length 60cm radius 3cm limit y -150deg..0deg
  segment hook  parent boom length 30cm radius 2cm limit y -120deg..120deg
}

pose lift for crane {
  mast y 30deg
  boom y -80deg
  hook y 60deg
}

script lifting for crane {
  fps 30
  key rest then 29
  key lift then 29
  key rest
}

tracker rig_suit for crane {
  calibration "rig.json"
  rate 120Hz
  led 50 51 52 -> base
  led 40 41 42 -> mast
  led 7 9 -> boom
  led 100 101 102 103 -> hook
}

tracker suit for human {
  led 1 2 3 -> left_forearm
}

tracker lonely for crane {
  led 5 -> boom
}

scene works {
  fps 30
  frames 0..59
  figure jib : crane { at 0m 0m 0.2m; play lifting from 0 }
}
"""


@pytest.fixture(scope="module")
def crane(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("crane")
    from marionette_lang.tracking.optics.calibrate import calibrate
    from marionette_lang.tracking.optics.camera import quantize, save_rig

    rig = default_rig()
    lights = grid_lights()
    uv = rig.project(lights)
    spots = dequantize(quantize(uv + np.random.default_rng(2).normal(0.0, 0.3, uv.shape)))
    save_rig(folder / "rig.json", calibrate(lights, spots, names=[c.name for c in rig.cameras])[0])
    (folder / "crane.mar").write_text(CRANE)
    return folder / "crane.mar"


def test_cli_wears_the_trackers_garment_and_the_take_solves(tmp_path: Path, crane: Path) -> None:
    """`--tracker` sews the tracker's own groups, with its ids, on a class of the user's: the stream
    carries exactly those LEDs, each group's mean is its segment's distal joint, and the offline
    pipeline solves the take back to the truth."""
    from marionette_lang.tracking.solving.pipeline import process, read_rig

    code, received = _cli(tmp_path, str(crane), "--scene", "works", "--tracker", "rig_suit")
    assert code == 0
    batch, events = decode_all(received)
    assert events == []
    frame = batch.frame(0)
    assert sorted(int(i) for i in frame.cameras[0]["id"]) == [7, 9, 40, 41, 42, 50, 51, 52, 100, 101, 102, 103]
    truth = np.load(tmp_path / "truth.npz")
    assert truth["led_ids"].tolist() == [50, 51, 52, 40, 41, 42, 7, 9, 100, 101, 102, 103]  # column k's id
    diags = Diagnostics()
    program = compile_path(crane, diags)
    assert program is not None
    body = program.scene("works").figures[0].body
    leds, groups = truth["leds"], truth["led_group"]
    ends = segment_ends(body, _crane_world(program.scene("works"), truth))[1]
    for g, seg in enumerate(["base", "mast", "boom", "hook"]):
        np.testing.assert_allclose(leds[:, groups == g].mean(1), ends[:, body.index(seg)], atol=1e-9)
    tracker = next(t for t in program.trackers if t.name == "rig_suit")
    solved = process(batch.codes(), 120.0, tracker, body, read_rig(tracker))
    skel = skeleton(body)
    joints = _crane_joints(skel, solved.angles, solved.root_at)
    error = np.sqrt(np.mean(np.sum((joints - truth["joints"]) ** 2, axis=-1)))
    print(f"\ncrane through its own tracker's garment: {1e3 * error:.2f} mm joint RMS")
    assert error <= 0.005, f"{1e3 * error:.1f} mm RMS"


@pytest.mark.parametrize(("tracker", "message"), [
    ("rig_sut", "no tracker `rig_sut`; did you mean `rig_suit`"),
    ("suit", "tracker `suit` is for class human; figure `jib` is a crane"),
    ("lonely", "a group of one LED"),
])
def test_cli_refuses_a_garment_it_cannot_sew(tmp_path: Path, crane: Path, tracker: str, message: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    code, received = _cli(tmp_path, str(crane), "--scene", "works", "--tracker", tracker)
    assert code == 1 and received == b""
    assert message in capsys.readouterr().out


def test_a_body_with_only_some_human_names_gets_every_segment(tmp_path: Path) -> None:
    """Not std.human (a BVH import may call one joint `head`): a group on every segment with length."""
    path = tmp_path / "neck.mar"
    path.write_text("marionette 1\nclass neck {\n  segment base parent root length 0cm\n"
                    "  segment stalk parent base length 40cm\n  segment head parent stalk length 20cm\n}\n")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, [diags.render(d) for d in diags.items]
    body = program.bodies[0]
    assert [body.names[s] for s in garment(body).groups] == ["stalk", "head"]  # not base: no length


def _crane_world(scene: Scene, truth: np.lib.npyio.NpzFile) -> np.ndarray:
    from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms

    fig = scene.figures[0]
    skel = skeleton(fig.body)
    angles = truth["angles"]
    root_at = truth["joints"][:, 0] - np.array(fig.at)
    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at),
                            placement_matrix(fig.at, fig.facing))


def _crane_joints(skel: Skeleton, angles: np.ndarray, root_at: np.ndarray) -> np.ndarray:
    from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms

    return world_transforms(skel, local_transforms(skel, joint_angles(skel, angles), root_at))[..., :3, 3]
