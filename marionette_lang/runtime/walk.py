"""The thesis's walk simulation (chapter 5, "A Walk Simulation"): a synthetic walker after Cutting.

Kinematic and descriptive: 13 points per frame from closed-form functions of time, all
frames at once. Every limb length is a fixed fraction of the torso; the hips and shoulders
move on ellipses about the trunk's steady progression; a standing foot stays planted while
the swinging foot and the arms swing like pendulums; lean and swing grow with speed.
docs/walk.md states the model for users, with every constant below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WALK_POINTS = ("head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
               "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")
TIMINGS = ("angular", "even")

# Dimensions as fractions of an equivalent stature H = torso / TORSO: Drillis and Contini's
# proportions with std.human's choices (docs/std-human.md), so walker and standard body share
# one shape. The torso runs from the line of the hip joints to the line of the shoulders.
TORSO = 0.818 - 0.530
THIGH, SHANK, ANKLE = 0.245, 0.246, 0.039
UPPER_ARM, FOREARM = 0.186, 0.146
HIP_HALF, SHOULDER_HALF = 0.0486, 0.1035  # half the distances between the joint centres
HEAD_TOP = 1.0 - 0.818  # shoulder line to the top of the head
BALL = 0.11  # ankle to the ball of the foot, the pivot of heel rise

# Gait. A step lasts step / speed; each leg stands for 1 + DOUBLE steps and swings for 1 - DOUBLE.
# "Likewise" amplitudes grow in proportion to speed / REFERENCE_SPEED, up to CAPS.
REFERENCE_SPEED = 1.3  # m/s
DOUBLE = 0.2  # double support, as a fraction of a step (10% of the gait cycle, twice)
REACH = 0.97  # the newest standing leg: hip-to-ankle distance as a fraction of the leg's length
TOE_OFF_REACH = 0.93  # the trailing leg's at toe-off: its knee bends as its heel rises
MAX_REACH = 0.995  # no leg straightens further: a swinging foot beyond it is drawn in toward the hip
SWAY = 0.25  # the trunk's sideways sway over the standing foot, in hip half-widths
LEAN = math.radians(4.0)  # forward lean of the trunk at the reference speed, likewise
ARM_FORWARD, ARM_BACKWARD = math.radians(7.0), math.radians(18.0)  # arm swing either side of the trunk, likewise
ELBOW, ELBOW_SWING = math.radians(12.0), math.radians(18.0)  # elbow bend, and more on the forward swing, likewise
LIFT = 0.05  # swinging foot's clearance, in leg lengths, likewise
RETRACT = 0.04  # swinging foot's reach past its landing point, in steps, likewise
CAPS = {"lean": math.radians(12.0), "forward": math.radians(10.0), "backward": math.radians(28.0),
        "elbow": math.radians(60.0), "lift": 0.15, "retract": 0.12}
GRID = 512  # samples of one step for the angular clock


@dataclass(frozen=True)
class WalkParams:
    """A walk as the language writes it; invalid values raise ValueError (the compiler's diagnostics)."""

    torso: float = 0.55  # m: hip-joint line to shoulder line of the walker; every limb length keyed to it
    hip_excursion: float = 0.03  # m: each hip's swing forward and back as the pelvis turns
    shoulder_excursion: float = 0.02  # m: each shoulder's, against the hip on its side
    step: float = 0.70  # m per step
    speed: float = 1.3  # m/s
    steps: int = 6
    timing: str = "angular"  # "angular" (the thesis's) or "even"
    frames: int = 120  # angular timing only: frames for all steps, first and last included

    def __post_init__(self) -> None:
        for name in ("torso", "step", "speed"):
            if not _positive(getattr(self, name)):
                raise ValueError(f"walk {name} must be positive, not {getattr(self, name)}")
        dims = Walker.of(self.torso)
        for name, half in (("hip_excursion", dims.hip_half), ("shoulder_excursion", dims.shoulder_half)):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0.0 <= value < half):
                raise ValueError(f"walk {name} must lie in 0..{half:.4g} m (half the walker's "
                                 f"{name.split('_')[0]} width at torso {self.torso:g} m), not {value}")
        if self.step > 2.0 * dims.max_half_step:
            raise ValueError(f"walk step {self.step:g} m is too long for a walker of torso {self.torso:g} m: "
                             f"its legs reach at most {2.0 * dims.max_half_step:.3g} m")
        if not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"walk steps must be a whole number >= 1, not {self.steps}")
        if self.timing not in TIMINGS:
            raise ValueError(f"walk timing must be angular or even, not {self.timing!r}")
        if not isinstance(self.frames, int) or self.frames < 2:
            raise ValueError(f"walk frames must be a whole number >= 2, not {self.frames}")

    @property
    def duration(self) -> float:
        """Seconds for all steps."""
        return self.steps * self.step / self.speed


@dataclass(frozen=True)
class Walker:
    """The walker's dimensions in metres."""

    thigh: float
    shank: float
    ankle: float
    upper_arm: float
    forearm: float
    hip_half: float
    shoulder_half: float
    head_top: float
    ball: float

    @staticmethod
    def of(torso: float) -> Walker:
        h = torso / TORSO
        return Walker(*(f * h for f in (THIGH, SHANK, ANKLE, UPPER_ARM, FOREARM, HIP_HALF, SHOULDER_HALF,
                                        HEAD_TOP, BALL)))

    @property
    def leg(self) -> float:
        return self.thigh + self.shank

    @property
    def max_half_step(self) -> float:
        """The longest half step a standing leg spans with its hip still above knee height."""
        return REACH * self.leg * math.sqrt(0.75)


def _positive(value: object) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


def walk_frame_count(params: WalkParams, fps: float) -> int:
    """angular: `params.frames`; even: one frame per 1/fps from 0 to the duration, both ends included."""
    if not _positive(fps):
        raise ValueError(f"walk needs a positive frame rate, not {fps}")
    return params.frames if params.timing == "angular" else max(2, round(params.duration * fps) + 1)


def walk_times(params: WalkParams, fps: float) -> np.ndarray:
    """(F,) the walker's time in seconds at each frame.

    even: k / fps. angular (the thesis's): the legs' summed swing angle advances by the same
    amount every frame, from the first landing to the last. Steps mirror each other, so one
    step's clock, tabulated, serves them all.
    """
    count = walk_frame_count(params, fps)
    if params.timing == "even":
        return np.arange(count) / fps
    per_step = params.step / params.speed
    grid = np.linspace(0.0, per_step, GRID + 1)
    angles = _leg_angles(params, grid)
    travel = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(angles, axis=0)).sum(axis=1))])
    swept = np.linspace(0.0, params.steps, count)  # in steps' worth of swing
    whole = np.minimum(np.floor(swept), params.steps - 1)
    return (whole * per_step + np.interp((swept - whole) * travel[-1], travel, grid)).astype(np.float64)


def walk_points(params: WalkParams, fps: float) -> np.ndarray:
    """(F, 13, 3) metres in WALK_POINTS order: world +Z up, walking along +X from x = 0 (the
    pelvis centre, the mean of the hips, starts there), ground z = 0. The left foot lands at
    frame 0 and the last step ends on the last frame."""
    return points_at(params, walk_times(params, fps))


def points_at(params: WalkParams, t: np.ndarray) -> np.ndarray:
    """(F, 13, 3) the walker at times `t` (seconds); the gait repeats every two steps."""
    t = np.asarray(t, dtype=np.float64)
    dims = Walker.of(params.torso)
    lean = min(LEAN * _pace(params), CAPS["lean"])
    hips, centre = _pelvis(params, dims, t)
    axis = np.array([math.sin(lean), 0.0, math.cos(lean)])
    ahead = np.array([math.cos(lean), 0.0, -math.sin(lean)])  # forward, square to the leaning trunk
    neck = centre + params.torso * axis
    turn = _turn(params.shoulder_excursion, dims.shoulder_half, -np.cos(_phase(params, t)))
    out = np.empty((len(t), 13, 3))
    out[:, 0] = neck + np.array([0.0, 0.0, dims.head_top])  # the head is held upright
    for i, side in enumerate((1.0, -1.0)):
        shoulder = neck + side * (turn[:, :1] * ahead + turn[:, 1:] * np.array([0.0, 1.0, 0.0]))
        out[:, 1 + i] = shoulder
        out[:, 3 + i], out[:, 5 + i] = _arm(params, dims, t, shoulder, side, lean)
        out[:, 7 + i] = hips[i]
        out[:, 9 + i], out[:, 11 + i] = _leg(params, dims, t, hips[i], side)
    return out


def _pace(params: WalkParams) -> float:
    return params.speed / REFERENCE_SPEED


def _phase(params: WalkParams, t: np.ndarray) -> np.ndarray:
    """Stride phase: 0 when the left foot lands, pi when the right one does."""
    return np.pi * t * params.speed / params.step


def _turn(excursion: float, half: float, along: np.ndarray) -> np.ndarray:
    """(F, 2) a girdle end's (forward, sideways) offset from the girdle's centre when it swings
    `excursion * along` forward: the girdle turns rigidly, so the end stays `half` from the centre."""
    forward = excursion * along
    return np.stack([forward, np.sqrt(half * half - forward * forward)], axis=-1)


def _pelvis(params: WalkParams, dims: Walker, t: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """The hip joints and the pelvis centre. The pelvis turns about the vertical, each hip swinging
    `hip_excursion` forward as its leg reaches forward, while the trunk sways over the standing
    foot: each hip goes round an ellipse. The centre's height lets the newest standing leg keep
    REACH of its length: the bob of an inverted pendulum."""
    phase = _phase(params, t)
    offset = np.concatenate([_turn(params.hip_excursion, dims.hip_half, np.cos(phase)), np.zeros((len(t), 1))], axis=1)
    centre = np.stack([params.speed * t, SWAY * dims.hip_half * np.sin(phase), np.zeros_like(t)], axis=-1)
    newest = np.where(np.floor(t * params.speed / params.step) % 2 == 0, 1.0, -1.0)  # the left from even steps
    hip = centre + newest[:, None] * offset
    foot = _footprint(params, dims, t, newest)
    flat = np.hypot(hip[:, 0] - foot[:, 0], hip[:, 1] - foot[:, 1])
    centre[:, 2] = dims.ankle + np.sqrt(np.maximum((REACH * dims.leg) ** 2 - flat * flat, 0.0))
    return (centre + offset, centre - offset), centre


def _landed(params: WalkParams, t: np.ndarray, side: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """The step at which foot `side` (+1 left, -1 right) last landed, and the steps since. The left
    lands on even steps, the right on odd ones; one floor decides both, so the feet always agree."""
    steps = t * params.speed / params.step
    count = np.floor(steps)
    last = np.where((count % 2 == 0) == (np.asarray(side) > 0), count, count - 1.0)
    return last, steps - last


def _footprint(params: WalkParams, dims: Walker, t: np.ndarray, side: np.ndarray | float) -> np.ndarray:
    """(F, 3) the ankle of foot `side` standing flat where it last landed: half a step ahead of
    where the pelvis centre was then, under its hip."""
    last = _landed(params, t, side)[0]
    y = np.broadcast_to(np.asarray(side, dtype=np.float64) * dims.hip_half, t.shape)
    return np.stack([(last + 0.5) * params.step, y, np.full_like(t, dims.ankle)], axis=-1)


def _leg(params: WalkParams, dims: Walker, t: np.ndarray, hip: np.ndarray, side: float) -> tuple[np.ndarray, ...]:
    """Knee and ankle of one leg: flat on its footprint, then rolling onto the ball of the foot
    while the other foot takes the weight, then swinging to the next footprint."""
    since = _landed(params, t, side)[1]
    foot = _footprint(params, dims, t, side)
    ankle = foot.copy()
    rolling = (since > 1.0) & (since < 1.0 + DOUBLE)
    ankle[rolling] = _roll(dims, hip[rolling], foot[rolling], since[rolling] - 1.0)
    swinging = since >= 1.0 + DOUBLE
    if swinging.any():
        ankle[swinging] = _swing(params, dims, t[swinging], since[swinging], foot[swinging], side)
    return _knee(hip, ankle, dims)


def _roll(dims: Walker, hip: np.ndarray, foot: np.ndarray, into: np.ndarray) -> np.ndarray:
    """The trailing ankle, `into` steps into double support: the heel rises about the ball of the
    foot just enough that the leg's reach eases from REACH down to TOE_OFF_REACH at toe-off."""
    ease = 0.5 - 0.5 * np.cos(np.pi * into / DOUBLE)
    want = (REACH + (TOE_OFF_REACH - REACH) * ease) * dims.leg
    lateral = hip[:, 1] - foot[:, 1]
    reach = np.sqrt(np.maximum(want * want - lateral * lateral, 0.0))  # within the sagittal plane
    gx, gz = hip[:, 0] - (foot[:, 0] + dims.ball), hip[:, 2]
    size = np.hypot(gx, gz)
    radius = math.hypot(dims.ball, dims.ankle)
    towards = np.arctan2(gz, -gx)  # the hip seen from the ball, from the backward horizontal
    cos = np.clip((size * size + radius * radius - reach * reach) / (2.0 * radius * size), -1.0, 1.0)
    angle = np.maximum(towards - np.arccos(cos), math.atan2(dims.ankle, dims.ball))  # never below flat
    out = foot.copy()
    out[:, 0] = foot[:, 0] + dims.ball - radius * np.cos(angle)
    out[:, 2] = radius * np.sin(angle)
    return out


def _swing(params: WalkParams, dims: Walker, t: np.ndarray, since: np.ndarray, foot: np.ndarray,
           side: float) -> np.ndarray:
    """The swinging ankle, from toe-off to the next footprint two steps on: eased like a pendulum,
    lifted clear of the ground, and reaching a little past its landing point before it lands."""
    pace = _pace(params)
    u = (since - 1.0 - DOUBLE) / (1.0 - DOUBLE)
    off = t - (u * (1.0 - DOUBLE)) * params.step / params.speed  # when the toe left the ground
    hips = _pelvis(params, dims, off)[0]
    start = _roll(dims, hips[0 if side > 0 else 1], foot, np.full_like(t, DOUBLE))
    end = foot + np.array([2.0 * params.step, 0.0, 0.0])
    out = start + (end - start) * (0.5 - 0.5 * np.cos(np.pi * u))[:, None]
    past = u**4 * (1.0 - u) ** 2 * 6.0**6 / (4.0**4 * 2.0**2)  # 1 at u = 2/3, flat at both ends
    out[:, 0] += min(RETRACT * pace, CAPS["retract"]) * params.step * past
    out[:, 2] += min(LIFT * pace, CAPS["lift"]) * dims.leg * np.sin(np.pi * u) ** 2
    return out


def _knee(hip: np.ndarray, ankle: np.ndarray, dims: Walker) -> tuple[np.ndarray, np.ndarray]:
    """Knee and ankle of a two-link leg from the hip toward `ankle`, bending forward (+X). An ankle
    beyond MAX_REACH of the leg is drawn in along the line to the hip, so both links keep their
    lengths (late in the swing of a long step)."""
    gap = ankle - hip
    along = gap / np.linalg.norm(gap, axis=1, keepdims=True)
    dist = np.minimum(np.linalg.norm(gap, axis=1), MAX_REACH * dims.leg)
    ahead = np.array([1.0, 0.0, 0.0]) - along[:, :1] * along
    ahead /= np.linalg.norm(ahead, axis=1, keepdims=True)
    cos = (dims.thigh**2 + dist**2 - dims.shank**2) / (2.0 * dims.thigh * dist)
    knee = hip + dims.thigh * (cos[:, None] * along + np.sqrt(1.0 - cos * cos)[:, None] * ahead)
    return knee, hip + dist[:, None] * along


def _arm(params: WalkParams, dims: Walker, t: np.ndarray, shoulder: np.ndarray, side: float,
         lean: float) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist: a pendulum from the shoulder, swinging against the leg of its side, a
    little forward of the trunk and more behind it; the elbow bends more as the arm comes forward."""
    pace = _pace(params)
    ahead, behind = min(ARM_FORWARD * pace, CAPS["forward"]), min(ARM_BACKWARD * pace, CAPS["backward"])
    swing = 0.5 - 0.5 * side * np.cos(_phase(params, t))  # 0 back (its leg ahead) .. 1 forward
    arm = swing * (ahead + behind) - behind - lean  # from the vertical, + forward
    bend = ELBOW + min(ELBOW_SWING * pace, CAPS["elbow"]) * swing
    elbow = shoulder + dims.upper_arm * _hanging(arm)
    return elbow, elbow + dims.forearm * _hanging(arm + bend)


def _hanging(angle: np.ndarray) -> np.ndarray:
    """(F, 3) unit vectors hanging from the vertical by `angle` toward +X."""
    return np.stack([np.sin(angle), np.zeros_like(angle), -np.cos(angle)], axis=-1)


def _leg_angles(params: WalkParams, t: np.ndarray) -> np.ndarray:
    """(F, 2) each leg's hip-to-ankle line, radians from the vertical toward +X (the angular clock)."""
    p = points_at(params, t)
    gap = p[:, 11:13] - p[:, 7:9]
    return np.arctan2(gap[..., 0], -gap[..., 2])
