"""Scripting by enactment end to end (issue 5): `marionette simulate` films a figure at 120 Hz into a real
pseudo-terminal, `marionette record` records it from another, `marionette solve` turns the take into
angles, `marionette compile` writes USD, and UsdSkel's own evaluation is compared with the simulator's
truth. The two terminals are joined by a relay thread, as a cable would join two ports."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import tty
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from marionette_lang.commands.calibrate import grid_observations
from marionette_lang.tracking.optics.calibrate import calibrate, grid_lights
from marionette_lang.tracking.optics.camera import save_rig
from marionette_lang.tracking.simulator.leds import HUMAN_SEGMENTS, PER_GROUP
from marionette_lang.tracking.simulator.simulate import grid_frames
from marionette_lang.tracking.wire.decode import decode_all
from marionette_lang.tracking.wire.mtake import read_mtake

PATIENCE = 120.0  # seconds before a wait gives up: a guard against hanging, never a claim about speed
TRACKER = "tracker suit for human {\n  calibration \"calib/rig.json\"\n  rate 120Hz\n  filter lowpass 6Hz\n" + "".join(
    f"  led {' '.join(str(g * PER_GROUP + k) for k in range(PER_GROUP))} -> {seg}\n"
    for g, seg in enumerate(HUMAN_SEGMENTS)) + "}\n"
SOURCE = """marionette 1
use std.human

pose reach for human {
  left_arm      x 40deg  y -60deg
  left_forearm  y -70deg  z 30deg
  right_arm     x -20deg y -30deg
  left_thigh    y -30deg
  left_leg      y 40deg
  spine_lumbar  y -10deg
  head          z 20deg
}

pose crouch for human {
  left_thigh    y -60deg
  left_leg      y 70deg
  right_thigh   y -50deg
  right_leg     y 60deg
  right_arm     x -60deg y -80deg
  right_forearm y -90deg
  spine_thoracic y -15deg z 10deg
}

script act for human {
  fps 30
  interpolate bspline
  key rest   then 59
  key reach  then 59
  key crouch then 59
  key reach  then 59
  key crouch then 59
  key rest
}

pose spread for human {
  left_arm      x 50deg
  right_arm     x -50deg
  left_forearm  y -40deg
  right_forearm y -40deg
  spine_lumbar  y -10deg
  head          z 20deg
}

pose bend for human {
  left_thigh     y -30deg
  left_leg       y 40deg
  right_thigh    y -15deg
  right_leg      y 20deg
  spine_thoracic z 10deg
  left_arm       x 20deg
  right_arm      x -30deg
  right_forearm  y -60deg
}

script gesture for human {
  fps 30
  interpolate bspline
  key rest   then 59
  key spread then 59
  key bend   then 59
  key spread then 59
  key bend   then 59
  key rest
}

scene walking {
  fps 30
  frames 0..299
  figure wendy : female_50 { at -1.8m 0m 0m; walk { step 24cm speed 0.24m/s steps 10 timing even } }
}

scene acting {
  fps 30
  frames 0..299
  figure wendy : female_50 { at -0.5m 0m 0m; play act from 0 }
}

scene gesturing {
  fps 30
  frames 0..299
  figure wendy : female_50 { at -0.5m 0m 0m; play gesture from 0 }
}
"""
PLAYBACK = """marionette 1
use "{source}"

scene played {{
  fps 30
  frames 0..299
  figure wendy : female_50 {{ take "{take}" }}
}}
"""


def marionette(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "marionette_lang", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=PATIENCE)


class Cable:
    """Two pseudo-terminals joined: what the simulator writes into one, the recorder reads from the other."""

    def __init__(self) -> None:
        self.a, a_slave = os.openpty()
        self.b, b_slave = os.openpty()
        for fd in (a_slave, b_slave):
            tty.setraw(fd)
        self.slaves = (a_slave, b_slave)
        self.tx, self.rx = os.ttyname(a_slave), os.ttyname(b_slave)
        self.carried = 0
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._relay, daemon=True)
        self.thread.start()

    def _relay(self) -> None:
        while not self.done.is_set():
            ready, _, _ = select.select([self.a], [], [], 0.05)
            if ready:
                try:
                    data = os.read(self.a, 65536)
                except OSError:  # the simulator closed its end: nothing to carry until it reopens
                    continue
                view = memoryview(data)
                while view:
                    view = view[os.write(self.b, view):]
                self.carried += len(data)

    def close(self) -> None:
        self.done.set()
        self.thread.join(PATIENCE)
        for fd in (self.a, self.b, *self.slaves):
            os.close(fd)


def make_project(root: Path, scenes: str) -> Path:
    """A project folder: `scenes.mar` holding `scenes`, and calib/rig.json calibrated from a pass of the grid."""
    (root / "calib").mkdir()
    data, _ = grid_frames(noise=0.5, seed=3)
    batch, _ = decode_all(data)
    observed = grid_observations(batch.codes(), batch.number, len(grid_lights()))
    rig, _ = calibrate(grid_lights(), list(observed), ["left", "right"])
    save_rig(root / "calib" / "rig.json", rig)
    (root / "scenes.mar").write_text(scenes)
    return root


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The scene file with the tracker, and the rig calibrated from a pass of the grid."""
    return make_project(tmp_path_factory.mktemp("enact"), SOURCE + "\n" + TRACKER)


def enact(project: Path, scene: str, name: str, *extra: str) -> dict[str, np.ndarray]:
    """simulate -> pty -> record -> solve -> compile; the truth and UsdSkel's joints at the scene's frames."""
    take, truth = project / f"{name}.mtake", project / f"{name}.truth.npz"
    status = record_simulated(project, take, ["--tracker", "suit"],
                              ["--scene", scene, "--figure", "wendy", "--rate", "120Hz", "--noise", "0.5",
                               "--truth", truth.name, *extra], truth)
    out, solve_err = solve_and_play(project, take, "suit", name, truth)
    out["status"] = np.array(status + solve_err)
    return out


def record_simulated(project: Path, take: Path, record: list[str], simulate: list[str], truth: Path,
                     env: dict[str, str] | None = None, also: Callable[[], None] | None = None) -> str:
    """`record` from one end of a pty pair while `simulate` sends into the other, as a cable would:
    wait for the take to hold every frame the truth says was sent (and for `also`), then stop the
    recorder with SIGTERM, as Ctrl-C does; it must exit 0. Its stderr."""
    cable = Cable()
    recorder = subprocess.Popen([sys.executable, "-m", "marionette_lang", "record", "scenes.mar", "--port", cable.rx,
                                 *record, "--out", take.name], cwd=project, stderr=subprocess.PIPE, text=True, env=env)
    try:
        _wait(take.exists, "the recorder to open the port")
        sim = marionette("simulate", "scenes.mar", "--port", cable.tx, *simulate, cwd=project)
        assert sim.returncode == 0, sim.stdout + sim.stderr
        sent = len(np.load(truth)["time"])
        _wait(lambda: len(read_mtake(take).frames) >= sent, f"{sent} frames in the take")
        if also is not None:
            also()
    finally:
        recorder.send_signal(signal.SIGTERM)
        _, status = recorder.communicate(timeout=PATIENCE)
        cable.close()
    assert recorder.returncode == 0, status
    return status


def solve_and_play(project: Path, take: Path | str, suit: str, name: str, truth: Path) -> tuple[dict, str]:
    """`solve` the recorded take, play the angles in a scene, compile it, and read the USD joints back
    beside the simulator's truth; the dict and solve's stderr."""
    solved = marionette("solve", Path(take).name, "--tracker", suit, "scenes.mar", "-o", f"{name}.npz", cwd=project)
    assert solved.returncode == 0, solved.stderr
    (project / f"{name}.play.mar").write_text(PLAYBACK.format(source="scenes.mar", take=f"{name}.npz"))
    compiled = marionette("compile", f"{name}.play.mar", "-o", f"{name}.usda", cwd=project)
    assert compiled.returncode == 0, compiled.stdout + compiled.stderr
    out = dict(np.load(truth))
    out["usd"] = usd_joints(project / f"{name}.usda", list(out["joint_paths"]))
    out["solved"] = np.load(project / f"{name}.npz")["angles"]
    return out, solved.stderr


def _wait(condition, what: str) -> None:  # type: ignore[no-untyped-def]
    import time

    end = time.monotonic() + PATIENCE
    while not condition():
        assert time.monotonic() < end, f"gave up waiting for {what}"
        time.sleep(0.05)


def usd_joints(path: Path, paths: list[str]) -> np.ndarray:
    """(frames, joints, 3) world joint positions as UsdSkel evaluates them, in the truth's joint order."""
    stage = Usd.Stage.Open(str(path))
    root = stage.GetPrimAtPath("/played/wendy")
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/played/wendy/Skeleton")))
    order = [list(query.GetJointOrder()).index(p) for p in paths]
    frames = []
    for f in range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1):
        xf = np.array(UsdSkel.Root(root).ComputeLocalToWorldTransform(Usd.TimeCode(f)))
        world = np.array(query.ComputeJointSkelTransforms(Usd.TimeCode(f))) @ xf
        frames.append(world[order, 3, :3])
    return np.array(frames)


def errors(run: dict[str, np.ndarray]) -> tuple[float, float, int]:
    """Joint position RMS (m) over the scene's frames against the truth at the same instants (the take is
    at 120 Hz, the scene at 30 fps: frame k is sample 4k), joint angle RMS (degrees) over every sample
    of the solved take, and how many scene frames are missing."""
    usd, truth = run["usd"], run["joints"][::4]
    count = min(len(usd), len(truth))
    position = float(np.sqrt((np.linalg.norm(usd[:count] - truth[:count], axis=-1) ** 2).mean()))
    solved, true = run["solved"], run["angles"]
    turn = np.angle(np.exp(1j * (solved[:len(true)] - true[:len(solved)])))
    return position, float(np.degrees(np.sqrt((turn**2).mean()))), len(truth) - len(usd)


@pytest.mark.parametrize("scene", ["walking", "acting", "gesturing"])
def test_enacted_without_occlusion_matches_the_truth(project: Path, scene: str) -> None:
    run = enact(project, scene, scene)
    position, angle, missing = errors(run)
    print(f"\n{scene}: joint position RMS {1000 * position:.2f} mm, joint angle RMS {angle:.3f} deg")
    assert len(run["solved"]) == len(run["angles"])  # every frame sent is in the take
    assert missing == 0
    assert position <= 0.005
    assert angle <= 2.0


@pytest.mark.parametrize("scene", ["walking", "gesturing"])
def test_enacted_with_occlusion_and_dropout_loses_no_frame(project: Path, scene: str) -> None:
    """The walk, and a keyframed script whose poses the two cameras can see (arms out to the sides, a
    knee and the trunk bent). `acting`'s reach and crouch hide whole chains (an arm, both legs) from
    both cameras for up to 6 s: nothing recovers those, and it is not run here (docs/solving-takes.md)."""
    run = enact(project, scene, f"hidden_{scene}", "--occlusion", "--dropout", "1%")
    position, angle, missing = errors(run)
    print(f"\noccluded {scene}: joint position RMS {1000 * position:.2f} mm, joint angle RMS {angle:.3f} deg")
    assert len(run["solved"]) == len(run["angles"]) and missing == 0
    assert np.isfinite(run["solved"]).all()
    assert position <= 0.015
    assert (~run["visible"]).mean() > 0.3  # the occlusion was real: most LEDs were hidden from some camera
