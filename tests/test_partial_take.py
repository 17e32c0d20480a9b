"""A take of part of the body (issue 16, item 4): a garment on the arms alone is filmed by `marionette
simulate` into a real pseudo-terminal and recorded by `marionette record`; `take "arms.mtake" via
sleeves` over a walk drives only the segments the tracker binds. Read back with UsdSkel: every joint
off the arms is the walk-only compile's exactly, and the arms are those of the performer's own
angles over the same walk within the tracker's accuracy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdSkel
from test_enactment import make_project, marionette, record_simulated

from marionette_lang.core.take import Take, save_take
from marionette_lang.tracking.simulator.leds import PER_GROUP

ARMS = ("left_clavicle", "left_arm", "left_forearm", "left_hand", "right_clavicle", "right_arm", "right_forearm",
        "right_hand")
TRACKER = "tracker sleeves for human {\n  calibration \"calib/rig.json\"\n  rate 120Hz\n  filter lowpass 6Hz\n" + \
    "".join(
    f"  led {' '.join(str(g * PER_GROUP + k) for k in range(PER_GROUP))} -> {seg}\n"
    for g, seg in enumerate(ARMS)) + "}\n"
# The performer stands at the lab's origin with the trunk at rest and moves the arms only.
SOURCE = """marionette 1
use std.human

pose wide for human {
  left_arm      x 50deg  y -20deg
  right_arm     x -40deg y -30deg
  left_forearm  y -40deg
  right_forearm y -70deg z 20deg
  left_hand     y -20deg
}
pose fold for human {
  left_arm      x 20deg  y -60deg
  right_arm     x -30deg
  left_forearm  y -90deg
  right_forearm y -30deg
  right_hand    x 10deg
}
script arms for human {
  fps 30
  interpolate bspline
  key rest then 44
  key wide then 44
  key fold then 44
  key wide then 44
  key rest
}
scene sleeves {
  fps 30
  frames 0..179
  figure ann : female_50 { play arms from 0 }
}
""" + TRACKER
WALK = "walk { step 24cm speed 0.24m/s steps 6 timing even }"
PLAYBACK = f"""marionette 1
use "scenes.mar"

scene walked {{
  fps 30
  frames 0..179
  figure ann : female_50 {{ at -1m 0m 0m; {WALK} }}
}}
scene layered {{
  fps 30
  frames 0..179
  figure ann : female_50 {{ at -1m 0m 0m; {WALK}; take "arms.mtake" via sleeves }}
}}
scene expected {{
  fps 30
  frames 0..179
  figure ann : female_50 {{ at -1m 0m 0m; {WALK}; take "truth_arms.npz" }}
}}
"""


@pytest.fixture(scope="module")
def played(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, np.ndarray]]:
    """simulate the arms -> pty -> record -> compile the three scenes; the project and the truth."""
    project = make_project(tmp_path_factory.mktemp("partial"), SOURCE)
    take = project / "arms.mtake"
    record_simulated(project, take, ["--tracker", "sleeves"],
                     ["--scene", "sleeves", "--tracker", "sleeves", "--rate", "120Hz", "--noise", "0.5",
                      "--truth", "truth.npz"], project / "truth.npz")
    truth = dict(np.load(project / "truth.npz"))
    names = list(truth["segments"])
    arms = [names.index(s) for s in ARMS]
    save_take(project / "truth_arms.npz", Take("angles", 120.0, ARMS, "human", truth["angles"][:, arms],
                                               np.zeros((len(truth["time"]), 3)), source="the simulator's truth"))
    (project / "play.mar").write_text(PLAYBACK)
    for scene in ("walked", "layered", "expected"):
        compiled = marionette("compile", "play.mar", "--scene", scene, "-o", f"{scene}.usda", cwd=project)
        assert compiled.returncode == 0, compiled.stdout + compiled.stderr
    return project, truth


def joints(project: Path, scene: str) -> tuple[list[str], np.ndarray]:
    """Joint paths and (frames, joints, 3) world joint positions of /SCENE/ann in SCENE.usda, as UsdSkel
    evaluates them."""
    stage = Usd.Stage.Open(str(project / f"{scene}.usda"))
    root = stage.GetPrimAtPath(f"/{scene}/ann")
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"/{scene}/ann/Skeleton")))
    frames = []
    for f in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1):
        xf = np.array(UsdSkel.Root(root).ComputeLocalToWorldTransform(Usd.TimeCode(f)))
        frames.append((np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(f))) @ xf)[:, 3, :3])
    return [str(p) for p in query.GetJointOrder()], np.array(frames)


def test_an_arms_only_take_over_a_walk_leaves_the_walk_everywhere_else(played: tuple[Path, dict]) -> None:
    project, _ = played
    paths, walked = joints(project, "walked")
    _, layered = joints(project, "layered")
    on_arms = np.array([any(f"/{s}" in p for s in ARMS) for p in paths])
    assert on_arms.sum() >= len(ARMS) and (~on_arms).sum() >= 10  # hips, legs, feet, spine, neck, head
    assert np.array_equal(layered[:, ~on_arms], walked[:, ~on_arms])  # the legs and trunk: the walk, exactly
    assert np.abs(layered[:, on_arms] - walked[:, on_arms]).max() > 0.2  # the arms are the take's, not the walk's


def test_the_arms_follow_the_take_within_the_trackers_accuracy(played: tuple[Path, dict]) -> None:
    project, _ = played
    paths, layered = joints(project, "layered")
    _, expected = joints(project, "expected")  # the performer's true arm angles over the walk
    on_arms = np.array([any(f"/{s}" in p for s in ARMS) for p in paths])
    error = np.linalg.norm(layered[:, on_arms] - expected[:, on_arms], axis=-1)
    rms = float(np.sqrt((error**2).mean()))
    print(f"\narms over the walk: joint position RMS {1000 * rms:.2f} mm, max {1000 * error.max():.2f} mm")
    assert rms <= 0.005
    assert np.array_equal(layered[:, ~on_arms], expected[:, ~on_arms])
