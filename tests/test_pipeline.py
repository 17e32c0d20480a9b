"""The offline tracking pipeline (issue 5): frame numbering, LED groups, derived points, anatomy, errors,
and accuracy against the simulator's truth without a terminal in between (test_enactment has that)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Program
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.tracking.optics.calibrate import calibrate, grid_lights
from marionette_lang.tracking.optics.camera import default_rig, dequantize, quantize, save_rig
from marionette_lang.tracking.simulator.leds import HUMAN_SEGMENTS, PER_GROUP, garment, led_positions
from marionette_lang.tracking.simulator.simulate import simulate_frames
from marionette_lang.tracking.solving.groups import group_points, layout, pose, world_offsets
from marionette_lang.tracking.solving.pipeline import (
    MAX_FRAMES,
    PipelineError,
    anatomy,
    derived_mid,
    process,
    process_take,
    regular,
)
from marionette_lang.tracking.wire.decode import decode_all
from marionette_lang.tracking.wire.mtake import MtakeWriter
from marionette_lang.tracking.wire.protocol import Frame, encode_frame


def ids(segment: str) -> str:
    g = HUMAN_SEGMENTS.index(segment)
    return " ".join(str(g * PER_GROUP + k) for k in range(PER_GROUP))


LEDS = "".join(f"  led {' '.join(str(g * PER_GROUP + k) for k in range(PER_GROUP))} -> {seg}\n"
               for g, seg in enumerate(HUMAN_SEGMENTS))
SOURCE = f"""marionette 1
use std.human
tracker suit for human {{
  calibration "rig.json"
  rate 120Hz
  filter lowpass 6Hz
{LEDS}}}
tracker hips for human {{
  calibration "rig.json"
  led {ids("left_hip")} -> left_hip
  led {ids("right_hip")} -> right_hip
  led {ids("spine_lumbar")} -> spine_lumbar
  derive center_hip = mid(left_hip, right_hip)
}}
scene walking {{
  fps 30
  frames 0..59
  figure wendy : female_50 {{ at -1.2m 0m 0m; walk {{ step 24cm speed 0.24m/s steps 2 timing even }} }}
}}
"""


def save_calibrated_rig(path: Path, seed: int = 5, noise: float = 0.5) -> None:
    """The default two-camera rig calibrated from the grid's lights as the cameras see them (pixel
    noise of `noise`, then quantised to the wire's units), saved to `path`."""
    grid = grid_lights()
    uv = default_rig().project(grid)
    rig, _ = calibrate(grid, dequantize(quantize(uv + np.random.default_rng(seed).normal(0, noise, uv.shape))),
                       ["left", "right"])
    save_rig(path, rig)


@pytest.fixture(scope="module")
def program(tmp_path_factory: pytest.TempPathFactory) -> Program:
    root = tmp_path_factory.mktemp("pipeline")
    save_calibrated_rig(root / "rig.json")
    (root / "s.mar").write_text(SOURCE)
    diags = Diagnostics()
    compiled = compile_path(root / "s.mar", diags)
    assert compiled is not None, diags.render() if hasattr(diags, "render") else diags
    return compiled


def tracker(program: Program, name: str = "suit"):  # type: ignore[no-untyped-def]
    return next(t for t in program.trackers if t.name == name)


def human(program: Program):  # type: ignore[no-untyped-def]
    return next(b for b in program.bodies if b.name == "human")


def rig_of(program: Program):  # type: ignore[no-untyped-def]
    from marionette_lang.tracking.solving.pipeline import read_rig

    return read_rig(tracker(program))


def run(program: Program, occlusion: bool, dropout: float = 0.0, passes: int = 3):  # type: ignore[no-untyped-def]
    scene = program.scene("walking")
    data, truth = simulate_frames(scene, "wendy", 120.0, 0.5, occlusion, dropout, seed=2)
    batch, _ = decode_all(data)
    codes, _, lost = regular(batch)
    out = process(codes, 120.0, tracker(program), human(program), rig_of(program), passes=passes, lost=lost)
    skel = skeleton(human(program))
    joints = world_transforms(skel, local_transforms(skel, joint_angles(skel, out.angles), out.root_at))[..., :3, 3]
    return out, truth, float(np.sqrt((np.linalg.norm(joints - truth.joints, axis=-1) ** 2).mean()))


# --- frame numbering ------------------------------------------------------------------------------


def frames(numbers: list[int]) -> bytes:
    return b"".join(encode_frame(Frame.from_codes(n % (1 << 32), 1000 * i, np.full((2, 3, 2), 100 + i)))
                    for i, n in enumerate(numbers))


def test_lost_frames_become_empty_rows_and_repeats_keep_their_first_copy() -> None:
    batch, _ = decode_all(frames([10, 11, 11, 14, 15]))
    codes, kept, lost = regular(batch)
    assert len(codes) == 6 and lost == 2
    assert kept.tolist() == [0, 1, 4, 5]
    assert (codes[[2, 3]] == -1).all()
    assert codes[1, 0, 0, 0] == 101  # the first copy of frame 11, not the repeat (102)


def test_the_frame_counter_wraps() -> None:
    batch, _ = decode_all(frames([(1 << 32) - 2, (1 << 32) - 1, 0, 1]))
    codes, _, lost = regular(batch)
    assert len(codes) == 4 and lost == 0


def test_a_damaged_numbering_is_refused_before_allocating() -> None:
    batch, _ = decode_all(frames([0, MAX_FRAMES + 5]))
    with pytest.raises(PipelineError, match="numbering is damaged"):
        regular(batch)
    with pytest.raises(PipelineError, match="no frames"):
        regular(decode_all(b"")[0])


# --- groups and derived points --------------------------------------------------------------------


def test_groups_give_their_joints_from_any_seen_subset_once_the_pose_is_known(program: Program) -> None:
    body, scene = human(program), program.scene("walking")
    _, truth = simulate_frames(scene, "wendy", 120.0, 0.0, False, 0.0, seconds=0.2)
    wear = layout(tracker(program), body)
    skel = skeleton(body)
    leds = np.full((len(truth.time), 128, 3), np.nan)
    leds[:, :truth.leds.shape[1]] = truth.leds
    turns, distal = pose(body, truth.angles, truth.joints[:, 0])
    np.testing.assert_allclose(group_points(leds, wear), distal[:, wear.segments], atol=1e-9)
    leds[:, 1::3] = np.nan  # one of each three hidden: the plain mean is off, the refined one is not
    plain = np.linalg.norm(group_points(leds, wear) - distal[:, wear.segments], axis=-1)
    assert plain.min() > 0.01
    refined = group_points(leds, wear, world_offsets(turns, wear))
    np.testing.assert_allclose(refined, distal[:, wear.segments], atol=1e-9)
    assert skel.size == truth.joints.shape[1]
    # the layout is the simulator's garment: same LED places from the same pose
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, truth.angles), truth.joints[:, 0]))
    np.testing.assert_allclose(led_positions(body, world, garment(body))[0], truth.leds, atol=1e-9)


def test_mid_of_the_hips_is_the_center_hip_of_an_untilted_figure_and_tilt_costs_what_the_docs_say(
        program: Program) -> None:
    body = human(program)
    li, ri, ci = (body.index(n) for n in ("left_hip", "right_hip", "center_hip"))
    rest = np.array([s.rest for s in body.segments])
    _, at_rest = pose(body, rest[None], np.array(body.root_at)[None])
    angles = np.repeat(rest[None], 3, axis=0)
    angles[:, ci, 2] = np.radians([0.0, 50.0, 170.0])  # turned about the vertical: still exact
    _, turned = pose(body, angles, np.array([[0.3, -0.2, 0.9]] * 3))
    got = derived_mid(turned[:, li], turned[:, ri], at_rest[0, [li, ri]], at_rest[0, ci])
    np.testing.assert_allclose(got, turned[:, ci], atol=1e-12)
    tilted = rest.copy()
    tilted[ci, 1] = np.radians(10.0)  # the pelvis tilted about the hip line
    _, tilt = pose(body, tilted[None], np.array(body.root_at)[None])
    miss = np.linalg.norm(derived_mid(tilt[:, li], tilt[:, ri], at_rest[0, [li, ri]], at_rest[0, ci]) - tilt[:, ci])
    assert 0.012 < miss < 0.016


def test_anatomy_of_std_human_has_the_limb_chains(program: Program) -> None:
    names, model = anatomy(tracker(program), human(program))
    chains = {(c.proximal, c.middle, c.distal) for c in model.chains}
    for side in ("left", "right"):
        assert (f"{side}_clavicle", f"{side}_arm", f"{side}_forearm") in chains  # the elbow
        assert (f"{side}_hip", f"{side}_thigh", f"{side}_leg") in chains  # the knee
    assert ("left_forearm", "left_hand") in model.rigid
    assert set(names) == set(HUMAN_SEGMENTS)


# --- accuracy --------------------------------------------------------------------------------------


def test_without_occlusion_the_pipeline_is_within_a_millimetre(program: Program) -> None:
    out, truth, rms = run(program, occlusion=False)
    print(f"\njoint position RMS without occlusion: {1000 * rms:.2f} mm")
    assert out.angles.shape == truth.angles.shape and out.seen == 1.0
    assert rms < 0.001


def test_under_occlusion_refining_the_groups_from_the_pose_is_what_makes_it_accurate(program: Program) -> None:
    out, _, refined = run(program, occlusion=True, dropout=0.01)
    _, _, plain = run(program, occlusion=True, dropout=0.01, passes=1)
    print(f"\njoint position RMS under occlusion: one pass {1000 * plain:.1f} mm, three {1000 * refined:.1f} mm")
    assert np.isfinite(out.angles).all()
    assert 0.3 < out.seen < 0.95
    assert refined < 0.015
    assert refined < 0.6 * plain


def test_lost_frames_are_filled_not_dropped(program: Program) -> None:
    data, truth = simulate_frames(program.scene("walking"), "wendy", 120.0, 0.5, False, 0.0, seconds=1.0)
    batch, _ = decode_all(data)
    keep = np.ones(len(batch), bool)
    keep[[20, 21, 22, 60]] = False
    kept = b"".join(data[o:o + s] for o, s, k in zip(batch.offset, np.diff([*batch.offset, len(data)]), keep,
                                                      strict=True) if k)
    codes, _, lost = regular(decode_all(kept)[0])
    out = process(codes, 120.0, tracker(program), human(program), rig_of(program), lost=lost)
    assert lost == 4 and len(out.angles) == len(truth.angles)
    assert np.isfinite(out.angles).all()
    turn = np.angle(np.exp(1j * (out.angles - truth.angles)))
    assert np.degrees(np.abs(turn[20:23]).max()) < 2.0


def test_a_hip_derived_center_is_solved(program: Program) -> None:
    scene = program.scene("walking")
    _, truth = simulate_frames(scene, "wendy", 120.0, 0.0, False, 0.0, seconds=0.5)
    codes = np.full((len(truth.time), 2, 128, 2), -1, np.int16)
    codes[:, :, :truth.codes.shape[2]] = np.moveaxis(truth.codes, 0, 1)
    body = human(program)
    out = process(codes, 120.0, tracker(program, "hips"), body, rig_of(program))
    ci = body.index("center_hip")
    _, distal = pose(body, truth.angles, truth.joints[:, 0])
    miss = np.linalg.norm(out.points[:, ci] - distal[:, ci], axis=-1)
    print(f"\nderived center hip: median {1000 * np.median(miss):.1f} mm off (the walk tilts the pelvis)")
    assert np.isfinite(out.points[:, ci]).all() and np.median(miss) < 0.03


# --- inputs ----------------------------------------------------------------------------------------


def test_unusable_inputs_are_one_line_errors(program: Program, tmp_path: Path) -> None:
    suit = tracker(program)
    with pytest.raises(PipelineError, match=r"not a \.mtake|cannot read"):
        process_take(tmp_path / "missing.mtake", suit, human(program))
    empty = tmp_path / "empty.mtake"
    with MtakeWriter(empty, {"tracker": "suit"}):
        pass
    with pytest.raises(PipelineError, match="no frames"):
        process_take(empty, suit, human(program))
    from dataclasses import replace

    some = tmp_path / "some.mtake"
    with MtakeWriter(some, {"tracker": "suit"}) as out:
        out.write_frames(frames([0, 1, 2]))
    with pytest.raises(PipelineError, match=r"tracker `suit`: .*nowhere\.json"):
        process_take(some, replace(suit, calibration="nowhere.json"), human(program))
    with pytest.raises(PipelineError, match="has no `calibration"):
        process_take(some, replace(suit, calibration=""), human(program))
