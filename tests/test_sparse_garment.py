"""A sparse garment (issue 14): no groups on the spine, `derive center_hip`, an elbow nobody marked. The
suit is simulated wearing it (`marionette simulate --tracker`), recorded, solved and compiled end to end
as in test_enactment, and UsdSkel's joints are compared with the simulator's truth. The pipeline fits
such a garment as one body (tracking.solving.sparse); a complete one keeps the per-segment solve."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_enactment import SOURCE, errors, make_project, record_simulated, solve_and_play

from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.tracking.simulator.leds import HUMAN_SEGMENTS, PER_GROUP
from marionette_lang.tracking.simulator.simulate import simulate_frames, tracker_garment
from marionette_lang.tracking.solving.pipeline import process, read_rig, regular
from marionette_lang.tracking.solving.sparse import sparse
from marionette_lang.tracking.wire.decode import decode_all

SPINE = ("spine_lumbar", "spine_thoracic", "center_hip")


def tracker(name: str, without: tuple[str, ...], derive: bool) -> str:
    leds = "".join(f"  led {' '.join(str(g * PER_GROUP + k) for k in range(PER_GROUP))} -> {seg}\n"
                   for g, seg in enumerate(HUMAN_SEGMENTS) if seg not in without)
    return (f"tracker {name} for human {{\n  calibration \"calib/rig.json\"\n  rate 120Hz\n  filter lowpass 6Hz\n{leds}"
            + ("  derive center_hip = mid(left_hip, right_hip)\n" if derive else "") + "}\n")


TRACKERS = (tracker("suit", (), False) + tracker("beltless", ("center_hip",), True) + tracker("sparse", SPINE, True)
            + tracker("elbowless", (*SPINE, "left_arm"), True))


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_project(tmp_path_factory.mktemp("sparse"), SOURCE + "\n" + TRACKERS)


def program(project: Path):  # type: ignore[no-untyped-def]
    diags = Diagnostics()
    compiled = compile_path(project / "scenes.mar", diags)
    assert compiled is not None, diags
    return compiled


def enact(project: Path, suit: str, name: str, *extra: str) -> dict[str, np.ndarray]:
    """simulate --tracker SUIT -> pty -> record -> solve -> compile, as test_enactment.enact with `suit`."""
    take, truth = project / f"{name}.mtake", project / f"{name}.truth.npz"
    record_simulated(project, take, ["--tracker", suit],
                     ["--scene", "walking", "--figure", "wendy", "--tracker", suit, "--rate", "120Hz", "--noise", "0.5",
                      "--truth", truth.name, *extra], truth)
    return solve_and_play(project, take.name, suit, name, truth)[0]


def joint_rms(run: dict[str, np.ndarray], joint: str) -> float:
    """One joint's position RMS (m) over the scene's frames, as `errors` counts them all."""
    k = next(i for i, p in enumerate(run["joint_paths"]) if str(p).endswith(f"/{joint}"))
    usd, truth = run["usd"], run["joints"][::4]
    count = min(len(usd), len(truth))
    return float(np.sqrt((np.linalg.norm(usd[:count, k] - truth[:count, k], axis=-1) ** 2).mean()))


def test_only_a_garment_that_leaves_the_per_segment_solve_guessing_is_fitted_as_one_body(project: Path) -> None:
    compiled = program(project)
    body = next(b for b in compiled.bodies if b.name == "human")
    reasons = {t.name: sparse(t, body) for t in compiled.trackers}
    assert reasons["suit"] == ()  # the neck carries no group, but lies inside the thorax: no garment marks it
    assert set(reasons["sparse"]) == {"`spine_lumbar` has no group", "`spine_thoracic` has no group"}
    assert reasons["beltless"] == ()  # a derived center hip alone: the per-segment solve, offline as live
    assert set(reasons["elbowless"]) - set(reasons["sparse"]) == {"`left_arm` has no group"}


def test_the_sparse_garment_walks_within_ten_millimetres(project: Path) -> None:
    run = enact(project, "sparse", "sparse_walk")
    position, angle, missing = errors(run)
    print(f"\nsparse garment, clean walk: joint position RMS {1000 * position:.2f} mm, joint angle RMS {angle:.2f} deg")
    assert missing == 0 and len(run["solved"]) == len(run["angles"])
    worn = {str(run["segments"][s]) for s in run["led_segment"]}
    assert worn == set(HUMAN_SEGMENTS) - set(SPINE)  # the simulated suit wore the sparse garment
    assert position <= 0.010


def test_the_elbow_falls_out_of_shoulder_and_wrist(project: Path) -> None:
    run = enact(project, "elbowless", "elbowless_walk")
    position, _, _ = errors(run)
    elbow = joint_rms(run, "left_forearm")  # the forearm's joint is the elbow
    print(f"\nno group on left_arm, clean walk: joint position RMS {1000 * position:.2f} mm, "
          f"the left elbow {1000 * elbow:.2f} mm RMS")
    assert position <= 0.010
    assert elbow <= 0.005


def test_hidden_groups_are_carried_by_the_gap_filler_under_occlusion(project: Path) -> None:
    """Under occlusion the feet's groups go wholly unseen for stretches: the refit stands the gap filler's
    points in for them, where a fit to the seen LEDs alone holds the hidden limb still."""
    compiled = program(project)
    scene, body = compiled.scene("walking"), next(b for b in compiled.bodies if b.name == "human")
    suit = next(t for t in compiled.trackers if t.name == "sparse")
    data, truth = simulate_frames(scene, "wendy", 120.0, 0.5, True, 0.01, seed=2,
                                  wear=tracker_garment(compiled, scene, "wendy", "sparse"))
    codes, _, lost = regular(decode_all(data)[0])
    out = process(codes, 120.0, suit, body, read_rig(suit), lost=lost)
    skel = skeleton(body)
    joints = world_transforms(skel, local_transforms(skel, joint_angles(skel, out.angles), out.root_at))[..., :3, 3]
    rms = float(np.sqrt((np.linalg.norm(joints - truth.joints, axis=-1) ** 2).mean()))
    print(f"\nsparse garment, occluded walk with 1% dropout: joint position RMS {1000 * rms:.1f} mm")
    assert np.isfinite(out.angles).all()
    assert rms <= 0.015
