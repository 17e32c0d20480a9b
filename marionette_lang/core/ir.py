"""The typed IR: frozen dataclasses, each with the span it came from.

Values are in base units (metres, radians, frames). Bodies are fully resolved
(inheritance applied, species scaled), and figures carry their motion as key
samples ready for the runtime, so nothing after the compiler looks at syntax.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from marionette_lang.core.diagnostics import Span

AXES = ("x", "y", "z")
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Lock:
    """`lock AXIS unless COND > THRESHOLD`: AXIS is held at 0 unless the condition holds."""

    axis: int
    cond_axis: int
    threshold: float
    span: Span


@dataclass(frozen=True, init=False)
class Segment:
    name: str
    parent: int  # index into Body.segments; -1 for the root
    length: float
    radius: float
    rest: Vec3
    limits: tuple[tuple[float, float] | None, ...]  # per axis; None is unbounded
    lock: Lock | None
    span: Span

    def __init__(self, name: str, parent: int, length: float, radius: float, rest: Vec3,
                 limits: tuple[tuple[float, float] | None, ...], lock: Lock | None, span: Span) -> None:
        # Stored straight into the instance's dict instead of the frozen dataclass's eight
        # `object.__setattr__` calls (as `Span` does): a large class makes 100,000 segments, and
        # they were a tenth of its bodies stage.
        d = self.__dict__
        d["name"] = name
        d["parent"] = parent
        d["length"] = length
        d["radius"] = radius
        d["rest"] = rest
        d["limits"] = limits
        d["lock"] = lock
        d["span"] = span


@dataclass(frozen=True)
class Body:
    """A resolved class or species: segments in joint order (parents first, DFS)."""

    name: str
    kind: str  # "class" or "species"
    class_name: str
    lineage: tuple[str, ...]  # the class and its ancestors, nearest first
    segments: tuple[Segment, ...]
    root_at: Vec3
    stature: float | None
    span: Span

    def index(self, name: str) -> int:
        for i, seg in enumerate(self.segments):
            if seg.name == name:
                return i
        raise KeyError(name)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.segments)


@dataclass(frozen=True)
class PoseValues:
    """A pose resolved for one body: every segment's angles and the root translation."""

    angles: tuple[Vec3, ...]
    root_at: Vec3


INTERPOLATIONS = ("linear", "spline", "bspline", "slerp")
EASES = ("linear", "in", "out", "in_out", "hold")


@dataclass(frozen=True)
class Track:
    """`track SEG { at N AXIS ANGLE [ease E] }` for one axis: its own timeline over the keys'.

    `eases[i]` shapes the interval that leaves point i (the last point's ease is unused).
    """

    segment: int
    axis: int
    frames: tuple[float, ...]  # script frames, increasing
    values: tuple[float, ...]
    eases: tuple[str, ...]
    span: Span


@dataclass(frozen=True)
class Layer:
    """How a motion source lies over what is below it on its figure (issue 16; docs/motion.md, "Layers").

    `segments` are the segments it drives (body indices, increasing; None: every segment), the root's
    translation going with the root segment. Written after the source: `add` adds its rotations to
    what is below instead of replacing them, `weight W` (0..1) mixes it in, `blend N` crossfades it
    in over the N scene frames from its start.
    """

    segments: tuple[int, ...] | None = None
    add: bool = False
    weight: float = 1.0
    blend: int = 0
    span: Span | None = None  # the layer options as written; None when there are none

    @property
    def plain(self) -> bool:
        """Replaces what is below at full weight from its first frame: the only kind before issue 16."""
        return not self.add and self.weight == 1.0 and self.blend == 0

    def describe(self) -> str:
        """The options as written in the figure (`add weight 0.5 blend 10`), empty for a plain layer."""
        words = ["add"] if self.add else []
        if self.weight != 1.0:
            words.append(f"weight {self.weight:g}")
        if self.blend:
            words.append(f"blend {self.blend}")
        return " ".join(words)


FULL = Layer()


@dataclass(frozen=True)
class Clip:
    """One `play`: a script's keys resolved for the figure, starting at a scene frame.

    `eases[i]` shapes the interval from key i to key i + 1; `tracks` replace the keys'
    values for the segment axes they name.
    """

    script: str
    start: int
    rate: float  # script frames per scene frame (script fps / scene fps)
    key_frames: tuple[int, ...]
    keys: tuple[PoseValues, ...]
    span: Span
    interpolate: str = "linear"
    eases: tuple[str, ...] = ()  # one per key; empty means every interval is linear
    tracks: tuple[Track, ...] = ()
    layer: Layer = FULL

    @property
    def name(self) -> str:
        return f"script `{self.script}`"

    @property
    def length(self) -> float:
        """The last script frame anything in the clip is keyed at."""
        return float(max([self.key_frames[-1], *(t.frames[-1] for t in self.tracks)]))


@dataclass(frozen=True, eq=False)
class Samples:
    """A take or a walk: angles at consecutive frames of its own rate, from scene frame `start`.

    Missing samples have been filled by the compiler (and reported), so every value is finite.
    """

    source: str  # "take" or "walk"
    label: str  # the take's path, or "walk"
    start: int
    rate: float  # samples per scene frame (sample rate / scene fps)
    angles: np.ndarray  # (N, S, 3) radians
    root_at: np.ndarray  # (N, 3) metres
    span: Span
    layer: Layer = FULL

    @property
    def name(self) -> str:
        return f"take `{self.label}`" if self.source == "take" else "walk"

    @property
    def length(self) -> float:
        return float(len(self.angles) - 1)


Motion = Clip | Samples


@dataclass(frozen=True)
class CloudStyle:
    """`style cloud { points N seed S bones P% flesh "#rrggbb" bone "#rrggbb" }`; colours linear RGB."""

    points: int = 20000
    seed: int = 7
    bones: float = 0.3
    flesh: Vec3 = (0.1946, 0.0704, 0.0423)  # "#7a4b3a" in linear RGB
    bone: Vec3 = (0.8879, 0.8879, 0.8879)  # "#f2f2f2" in linear RGB


@dataclass(frozen=True)
class StickStyle:
    """`style stick { handless footless colour "#rrggbb" }`; the colour linear RGB, None for the cloud's bone."""

    handless: bool = False
    footless: bool = False
    colour: Vec3 | None = None


@dataclass(frozen=True)
class Light:
    """How the cloud is lit (issue 17): one distant light, Lambert on the points' normals.
    A point of linear colour c with world normal n is drawn
    c * colour * (ambient + (1 - ambient) * max(0, -n . direction))."""

    direction: Vec3 = (-0.5976, 0.3586, -0.7171)  # unit, the way the light travels: (-1, 0.6, -1.2)
    colour: Vec3 = (1.0, 1.0, 1.0)  # linear RGB
    ambient: float = 0.35  # the share of light that reaches every side
    on: bool = True  # `light { off }`: the cloud drawn in its flat colours


@dataclass(frozen=True)
class Styles:
    """Both styles of a figure (USD carries both) and the one drawn by default."""

    cloud: CloudStyle = CloudStyle()
    stick: StickStyle = StickStyle()
    default: str = "stick"
    light: Light = Light()


@dataclass(frozen=True)
class Figure:
    name: str
    body: Body
    at: Vec3
    facing: float
    clips: tuple[Motion, ...]  # ordered by start (then as written): layers, bottom first (docs/motion.md)
    span: Span
    styles: Styles = Styles()


@dataclass(frozen=True)
class Camera:
    """A viewpoint; `near`, `far`, `size` are the thesis's viewbox: clipping distances and the
    height of the view window at the near distance (so the vertical field of view is
    2 atan(size / 2 / near))."""

    name: str
    eye: Vec3
    target: Vec3
    span: Span
    near: float = 0.1
    far: float = 100.0
    size: float = 0.0828  # a 45 degree vertical field of view at near = 0.1 m
    # issue 17, cameras that frame their subject (runtime.camera evaluates them per frame):
    origin: str | None = None  # `globe ... around F`: eye and target are offsets from F's root at the first frame
    aim: str | None = None  # `around F`, `look at F`: the target is F's root at every frame
    follow: str | None = None  # `follow F`: eye and target move with F's root from the first frame on
    frame_all: bool = False  # `frame all`: the view's direction kept, moved to fit every figure's whole motion

    @property
    def moves(self) -> bool:
        """Whether the camera's transform changes from frame to frame."""
        return self.aim is not None or self.follow is not None

    @property
    def fixed(self) -> bool:
        """Whether `eye` and `target` are the camera's own, with nothing to evaluate."""
        return not self.moves and self.origin is None and not self.frame_all


@dataclass(frozen=True)
class Scene:
    name: str
    fps: float
    start: int
    end: int
    figures: tuple[Figure, ...]
    cameras: tuple[Camera, ...]
    span: Span

    @property
    def frame_count(self) -> int:
        return self.end - self.start + 1


@dataclass(frozen=True)
class LedGroup:
    """`led 1 2 3 -> left_forearm`: LEDs pulsed together, one virtual point at the segment's distal joint."""

    ids: tuple[int, ...]
    segment: int
    span: Span


@dataclass(frozen=True)
class Marker:
    """`marker lasi on center_hip at 6cm 12cm 2cm [weight W] [label "LASI"]`: a skin marker riding
    on a segment, at an offset in that segment's frame (metres), fed by a C3D or TRC label."""

    name: str
    segment: int
    offset: tuple[float, float, float]
    weight: float
    label: str  # the file's label that feeds it; matched ignoring case and a `Subject:` prefix
    span: Span


@dataclass(frozen=True)
class Derived:
    """`derive center_hip = mid(left_hip, right_hip)`: a segment's distal point made from others."""

    segment: int
    function: str
    args: tuple[int, ...]
    span: Span


@dataclass(frozen=True)
class Tracker:
    """A body-tracking suit bound to a class: its rig, rate, filter, LED groups and derived points."""

    name: str
    class_name: str
    calibration: str  # the rig.json path as written, relative to the declaring file
    path: str  # the declaring file
    rate: float | None  # Hz
    lowpass: float | None  # Hz, the cut-off of the low-pass filter
    groups: tuple[LedGroup, ...]
    derived: tuple[Derived, ...]
    span: Span
    markers: tuple[Marker, ...] = ()  # a marker set (issue 14), for C3D and TRC takes
    up: str = "z"  # the lab's up axis in those files: "z" (Vicon, Qualisys) or "y" (OpenSim's TRC)
    id_range: tuple[int, int] | None = None  # `ids A..B` (issue 16): the garment's block on a shared stream

    @property
    def led_ids(self) -> frozenset[int]:
        """The LED ids the garment claims on a stream: its `ids A..B` block, else the ids its groups bind."""
        if self.id_range is not None:
            return frozenset(range(self.id_range[0], self.id_range[1] + 1))
        return frozenset(i for g in self.groups for i in g.ids)

    def bound_to(self, own: Body, body: Body) -> Tracker:
        """A tracker names segments of its class (`own`); a figure of a class extending it may order
        its segments otherwise, so the bindings are re-indexed by name into the figure's `body`."""
        if own.names == body.names:
            return self
        at = [body.index(n) for n in own.names]
        return replace(self, groups=tuple(replace(g, segment=at[g.segment]) for g in self.groups),
                       derived=tuple(replace(d, segment=at[d.segment], args=tuple(at[a] for a in d.args))
                                     for d in self.derived),
                       markers=tuple(replace(m, segment=at[m.segment]) for m in self.markers))


@dataclass(frozen=True)
class Program:
    """A compiled file: its scenes, every body declared, the scenes of the file itself and its trackers."""

    scenes: tuple[Scene, ...]
    bodies: tuple[Body, ...]
    root_scenes: tuple[str, ...]  # scenes declared in the file that was compiled
    trackers: tuple[Tracker, ...] = ()

    def scene(self, name: str) -> Scene:
        return next(s for s in self.scenes if s.name == name)


class RecordingError(ValueError):
    """A recording that cannot be processed; the message is one line for the user."""


@dataclass(frozen=True)
class RecordedAt:
    """Where a take was performed in context (`marionette record --scene`): the scene and figure,
    and the scene frame of its first sample at the scene's fps then, so that `take ... via`
    plays it where it was performed (docs/takes.md, "In sync")."""

    scene: str
    figure: str
    frame: int  # scene frame of the take's first sample; negative within a count-in before frame 0
    fps: float  # the scene's fps when it was recorded


class Recorded(Protocol):
    """What a recording's processor gives back: angles at the recording's own rate."""

    angles: np.ndarray  # (F, S, 3) radians, segments in body order, already within the body's limits
    root_at: np.ndarray  # (F, 3) metres
    rate: float  # Hz
    warnings: tuple[str, ...]  # one line each, shown as W122
    recorded_at: RecordedAt | None  # None: a take recorded out of context (or a lab's file)


# `take "FILE" via TRACKER`: the recording at FILE, the tracker worn and the figure's body, solved.
# The command layer hands the compiler one per file suffix (`.mtake`: tracking's pipeline), so
# the compiler never imports what reads a suit; a processor raises RecordingError on bad input.
RecordingProcessor = Callable[[Path, Tracker, Body], Recorded]
