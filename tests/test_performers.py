"""Several performers on one stream (issue 16, item 3): `marionette simulate` films two figures at
once, each in its own garment (`ids 0..59`, `ids 64..123`), into a real pseudo-terminal; `marionette
record` records the one stream from another; `marionette compile` plays it on two figures, each
`take "duet.mtake" via` its own tracker, and UsdSkel's joints of each are compared with its own truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdSkel
from test_enactment import make_project, marionette, record_simulated

from marionette_lang.tracking.simulator.leds import HUMAN_SEGMENTS, PER_GROUP
from marionette_lang.tracking.wire.mtake import read_mtake

RATE = 60  # Hz: two 60-LED garments on two cameras make 982-byte frames; 60 a second use 64% of the line


def suit(name: str, first: int) -> str:
    """std.human's full garment with its ids from `first` on, in the block `ids first..first+59`."""
    lines = "".join(f"  led {' '.join(str(first + g * PER_GROUP + k) for k in range(PER_GROUP))} -> {seg}\n"
                    for g, seg in enumerate(HUMAN_SEGMENTS))
    return (f"tracker {name} for human {{\n  calibration \"calib/rig.json\"\n  rate {RATE}Hz\n  filter lowpass 6Hz\n"
            f"  ids {first}..{first + len(HUMAN_SEGMENTS) * PER_GROUP - 1}\n{lines}}}\n")


# Ann gestures in place; Bob glides round her, from behind her (for the left camera) to in front of
# her (for the right one), so each body hides some of the other's LEDs, and the take starts and ends
# with both in view (two cameras recover no limb hidden from the first frame or to the last).
SOURCE = """marionette 1
use std.human

pose spread for human {
  left_arm      x 50deg
  right_arm     x -50deg
  left_forearm  y -40deg
  right_forearm y -40deg
}
pose bend for human {
  left_arm       x 20deg
  right_arm      x -30deg
  right_forearm  y -60deg
  spine_thoracic z 10deg
}
pose g0 for human { root at -100cm 90cm 94cm }
pose g1 for human { root at -40cm 70cm 94cm; left_arm x 40deg; left_forearm y -50deg }
pose g2 for human { root at 40cm 75cm 94cm; right_arm x -40deg; right_forearm y -60deg }
pose g3 for human { root at 80cm 120cm 94cm }
script gesture for human {
  fps 30
  interpolate bspline
  key rest   then 44
  key spread then 44
  key bend   then 44
  key spread then 44
  key rest
}
script glide for human {
  fps 30
  interpolate bspline
  key g0 then 59
  key g1 then 59
  key g2 then 59
  key g3
}
scene duet {
  fps 30
  frames 0..179
  figure ann : female_50 { at -0.3m 0m 0m; play gesture from 0 }
  figure bob : female_50 { play glide from 0 }
}
""" + suit("suit_a", 0) + suit("suit_b", 64)
PLAYBACK = """marionette 1
use "scenes.mar"

scene played {
  fps 30
  frames 0..179
  figure ann : female_50 { take "TAKE" via suit_a }
  figure bob : female_50 { take "TAKE" via suit_b }
}
"""


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_project(tmp_path_factory.mktemp("performers"), SOURCE)


def usd_figure(path: Path, figure: str, paths: list[str]) -> np.ndarray:
    """(frames, joints, 3) world joints of /played/FIGURE as UsdSkel evaluates them, in `paths` order."""
    stage = Usd.Stage.Open(str(path))
    root = stage.GetPrimAtPath(f"/played/{figure}")
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"/played/{figure}/Skeleton")))
    order = [list(query.GetJointOrder()).index(p) for p in paths]
    frames = []
    for f in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1):
        xf = np.array(UsdSkel.Root(root).ComputeLocalToWorldTransform(Usd.TimeCode(f)))
        frames.append((np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(f))) @ xf)[order, 3, :3])
    return np.array(frames)


def perform(project: Path, name: str, *extra: str) -> tuple[dict[str, dict[str, np.ndarray]], str]:
    """simulate (both figures) -> pty -> record -> compile; each figure's truth with its USD joints."""
    take = project / f"{name}.mtake"
    record_simulated(project, take, ["--tracker", "suit_a", "--tracker", "suit_b"],
                     ["--scene", "duet", "--tracker", "ann=suit_a", "--tracker", "bob=suit_b", "--rate", f"{RATE}Hz",
                      "--noise", "0.5", "--truth", f"{name}.npz", *extra], project / f"{name}.ann.npz")
    assert read_mtake(take).header["tracker"] == "suit_a suit_b"
    (project / f"{name}.play.mar").write_text(PLAYBACK.replace("TAKE", take.name))
    compiled = marionette("compile", f"{name}.play.mar", "-o", f"{name}.usda", cwd=project)
    assert compiled.returncode == 0, compiled.stdout + compiled.stderr
    out = {}
    for figure in ("ann", "bob"):
        truth = dict(np.load(project / f"{name}.{figure}.npz"))
        truth["usd"] = usd_figure(project / f"{name}.usda", figure, list(truth["joint_paths"]))
        out[figure] = truth
    return out, compiled.stderr


def rms(run: dict[str, np.ndarray]) -> float:
    """Joint position RMS (m) over the scene's frames against the truth at the same instants (frame k
    of the 30 fps scene is sample 2k of the 60 Hz take)."""
    usd, truth = run["usd"], run["joints"][::RATE // 30]
    assert len(usd) == len(truth)
    return float(np.sqrt((np.linalg.norm(usd - truth, axis=-1) ** 2).mean()))


def test_two_performers_on_one_stream_each_match_their_own_truth(project: Path) -> None:
    runs, _ = perform(project, "clean")
    errors = {figure: rms(run) for figure, run in runs.items()}
    print("\nclean: " + ", ".join(f"{f} {1000 * e:.2f} mm" for f, e in errors.items()))
    assert runs["ann"]["led_ids"].tolist() == list(range(60))
    assert runs["bob"]["led_ids"].tolist() == list(range(64, 124))
    assert all(e <= 0.005 for e in errors.values())
    # each figure follows its own performer: against the other's truth it is metres off
    other = runs["bob"]["joints"][::RATE // 30]
    assert np.sqrt((np.linalg.norm(runs["ann"]["usd"] - other, axis=-1) ** 2).mean()) > 0.3


def test_two_performers_hiding_each_others_leds(project: Path) -> None:
    runs, _ = perform(project, "hidden", "--occlusion")
    errors = {figure: rms(run) for figure, run in runs.items()}
    print("\noccluded: " + ", ".join(f"{f} {1000 * e:.2f} mm" for f, e in errors.items()))
    assert all(e <= 0.015 for e in errors.values())
    assert all(np.isfinite(run["usd"]).all() for run in runs.values())
    for run in runs.values():  # the occlusion was real: some of each one's LEDs only the other's body hid
        assert run["hidden_by_others"].mean() > 0.002
        assert not (run["visible"] & run["hidden_by_others"]).any()
