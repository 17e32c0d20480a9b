"""The shared input of rows (5a) and (5b): a std.human figure in a 30-LED garment, filmed by the
simulator through two cameras for 10 s at 120 Hz (occlusion, 1% sample loss), and the tracker
and calibrated rig that read it back.

The motion is a 2 s script (both arms raised and bent, the left knee bent, back to rest) played
five times, so the figure stays inside the rig's view. The rig is calibrated the way a user would
calibrate it (`marionette calibrate`): the default rig films the calibration grid with 0.3 units
of sensor noise, and `calibrate` fits cameras and lookup tables to those 12-bit codes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from bench.timing import work_dir
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import Body, LedGroup, Tracker
from marionette_lang.tracking.optics.calibrate import calibrate, grid_lights
from marionette_lang.tracking.optics.camera import Rig, default_rig, dequantize, quantize
from marionette_lang.tracking.simulator.leds import Garment, garment
from marionette_lang.tracking.simulator.simulate import Truth, simulate_frames

RATE = 120.0
SECONDS = 10.0
DROPOUT = 0.01
NOISE = 0.5  # sensor units, the simulator's default
SEGMENTS = ("left_forearm", "right_forearm", "left_arm", "right_arm", "left_leg", "right_leg", "left_thigh",
            "right_thigh", "center_hip", "head")
SOURCE = """marionette 1
use std.human
pose reach for human {
  left_arm      x 10deg  y -20deg
  left_forearm  y -60deg
  right_arm     x -10deg y -30deg
  right_forearm y -70deg
  left_thigh    y -30deg
  left_leg      y 35deg
}
script reach_and_back for human {
  fps 30
  key rest  then 29
  key reach then 29
  key rest
}
scene tracked {
  fps 30
  frames 0..299
  figure ann : female_50 {
""" + "".join(f"    play reach_and_back from {k * 60}\n" for k in range(5)) + "  }\n}\n"


@dataclass(frozen=True, eq=False)
class Take:
    body: Body
    wear: Garment
    data: bytes  # the protocol stream, frame after frame
    truth: Truth
    tracker: Tracker
    rig: Rig  # calibrated, with lookup tables
    calibration_rms: tuple[float, ...]

    @property
    def frames(self) -> int:
        return len(self.truth.time)

    @property
    def leds(self) -> int:
        return self.wear.size


@lru_cache(maxsize=1)
def take() -> Take:
    path = work_dir("tracked") / "tracked.mar"
    path.write_text(SOURCE, encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None and not diags.has_errors, "\n".join(diags.render(d) for d in diags.items)
    figure = program.scene("tracked").figures[0]
    body = figure.body
    wear = garment(body, segments=SEGMENTS, per_group=3)
    data, truth = simulate_frames(program.scene("tracked"), figure, RATE, NOISE, True, DROPOUT, seed=5,
                                  seconds=SECONDS, wear=wear)
    rig = calibrated_rig()
    here = Span(str(path), 1, 1, 1, 1)  # LED i of the garment is id i; group g is on segment wear.groups[g]
    groups = tuple(LedGroup(tuple(int(i) for i in np.flatnonzero(wear.group == g)), int(s), here)
                   for g, s in enumerate(wear.groups))
    tracker = Tracker("suit", "human", "", str(path), RATE, 6.0, groups, (), here)
    return Take(body, wear, data, truth, tracker, rig, rig.rms)


def calibrated_rig() -> Rig:
    grid = grid_lights()
    truth = default_rig()
    uv = truth.project(grid)
    seen = dequantize(quantize(uv + np.random.default_rng(11).normal(0.0, 0.3, uv.shape)))
    rig, _ = calibrate(grid, seen, names=[c.name for c in truth.cameras])
    return rig


def group_truth(t: Take) -> np.ndarray:
    """(F, G, 3) where each group's point truly was: the mean of its LEDs is its segment's distal joint."""
    return np.stack([t.truth.leds[:, t.wear.group == g].mean(1) for g in range(len(t.wear.groups))], 1)
