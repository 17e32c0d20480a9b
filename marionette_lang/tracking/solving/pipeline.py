"""Tracked frames to joint angles: the host's processing of a take (docs/solving-takes.md).

The order is the thesis's: correct each camera through its lookup table, triangulate each LED,
average each LED group into one virtual point, low-pass filter, add the derived points, fill what
stayed hidden from history and anatomy, and solve the points to angles within the joint limits.
Groups are then refined from the solved pose (tracking.groups) and the later steps run again.
A sparse garment, whose points leave the per-segment solve guessing, has every LED fitted to the
whole body at once instead (tracking.solving.sparse).
Offline filtering is zero-phase; `live.LiveSolver` runs the same steps frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from marionette_lang.core.ir import AXES, Body, RecordedAt, RecordingError, Tracker
from marionette_lang.core.names import did_you_mean
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.solve import solve
from marionette_lang.runtime.vectors import unit
from marionette_lang.tracking.optics.camera import Rig, RigError, dequantize, load_rig
from marionette_lang.tracking.optics.triangulate import reconstruct
from marionette_lang.tracking.solving.filters import lowpass_offline, midpoint
from marionette_lang.tracking.solving.gaps import Anatomy, Chain, FillReport, fill_gaps
from marionette_lang.tracking.solving.groups import (
    Layout,
    facing_offsets,
    group_points,
    layout,
    pose,
    world_offsets,
)
from marionette_lang.tracking.solving.sparse import fit_garment, partial, sparse
from marionette_lang.tracking.wire.decode import FrameBatch

if TYPE_CHECKING:
    from marionette_lang.core.ir import Program
    from marionette_lang.core.take import Take

MAX_FRAMES = 4_000_000  # about 9 hours at 120 Hz: a longer span of frame numbers is damage, not a take
NOTICE = np.radians(2.0)  # a solved angle held further than this to its limit is reported
PASSES = 3  # solves: the first from plain group means, then two refinements from the solved pose


class PipelineError(RecordingError):
    """A take that cannot be processed; the message is one line for the user."""


@dataclass(frozen=True, eq=False)
class Processed:
    """A solved take at its own rate: frame k is at time[k] seconds from the first frame."""

    time: np.ndarray  # (F,) seconds
    points: np.ndarray  # (F, S, 3) what the solver was given (sparse: the joints the fitted LEDs give), NaN: none
    angles: np.ndarray  # (F, S, 3) radians, within the body's limits
    root_at: np.ndarray  # (F, 3) metres
    rate: float  # Hz
    lost: int  # frame numbers missing from the stream, filled like hidden points
    seen: float  # share of group samples with at least one LED triangulated
    fill: FillReport
    warnings: tuple[str, ...]
    observed: np.ndarray  # (F, G, 3) each LED group's point as the last pass measured it, unfiltered, NaN unseen
    recorded_at: RecordedAt | None = None  # where the take was performed in context (its header's `sync`)


def regular(batch: FrameBatch) -> tuple[np.ndarray, np.ndarray, int]:
    """(F, C, 128, 2) codes on the regular grid of frame numbers (lost frames all MISSING), the
    frame index of each kept frame, and how many were lost. Repeats keep their first copy."""
    if len(batch) == 0:
        raise PipelineError("the take holds no frames")
    step = np.diff(batch.number.astype(np.int64))
    step = (step + (1 << 31)) % (1 << 32) - (1 << 31)  # the 32-bit counter wraps
    index = np.concatenate([[0], np.cumsum(step)])
    index -= index.min()
    span = int(index.max()) + 1
    if span > MAX_FRAMES or span > 64 * len(batch) + 1024:
        raise PipelineError(f"frame numbers span {span:,} frames for {len(batch):,} frames recorded: "
                            "the take's numbering is damaged")
    kept, first = np.unique(index, return_index=True)
    codes = batch.codes()
    out = np.full((span, *codes.shape[1:]), -1, dtype=codes.dtype)
    out[kept] = codes[first]
    return out, kept, span - len(kept)


def anatomy(tracker: Tracker, body: Body) -> tuple[tuple[str, ...], Anatomy]:
    """Point names (segments with a point) and what the body knows about them: two-bone chains
    wherever a point, its parent's and its grandparent's are all tracked, rigid parent-child pairs."""
    bound = [g.segment for g in tracker.groups] + [d.segment for d in tracker.derived]
    names = tuple(body.names[s] for s in sorted(bound))
    have = set(bound)
    chains, rigid = [], []
    for s in sorted(have):
        p = body.segments[s].parent
        if p in have:
            rigid.append((body.names[p], body.names[s]))
            pp = body.segments[p].parent
            if pp in have and body.segments[p].length > 0 and body.segments[s].length > 0:
                chains.append(Chain.from_body(body, body.names[s], body.names[pp], body.names[p], body.names[s],
                                              _bend_axis(body, s)))
    return names, Anatomy(tuple(chains), tuple(rigid))


def _bend_axis(body: Body, s: int) -> str:
    """The axis a middle joint bends about: the one with the widest limit, twist (z) aside."""
    limits = body.segments[s].limits
    return max(AXES[:2], key=lambda a: -1.0 if limits[AXES.index(a)] is None
               else np.ptp(limits[AXES.index(a)]))  # type: ignore[arg-type]


def process(codes: np.ndarray, rate: float, tracker: Tracker, body: Body, rig: Rig, *,
            passes: int = PASSES, lost: int = 0, whole_body: bool | None = None) -> Processed:
    """(F, C, 128, 2) codes at `rate` Hz to a solved take (see the module docstring). `whole_body`
    None decides by the garment (tracking.solving.sparse; a partial one, binding no group that places
    the root, keeps the per-segment solve); False keeps the per-segment solve, as bench row 5a
    measures it, True fits every garment as one body."""
    if len(rig.cameras) != codes.shape[1]:
        raise PipelineError(f"the take has {codes.shape[1]} cameras, the rig {len(rig.cameras)}")
    wear = layout(tracker, body)
    leds = np.full((len(codes), codes.shape[2], 3), np.nan)
    try:  # only the LEDs the tracker binds
        leds[:, wear.ids] = reconstruct(rig, dequantize(codes[:, :, wear.ids]), axis=1).points
    except ValueError as exc:
        raise PipelineError(str(exc)) from None
    names, model = anatomy(tracker, body)
    seen = float(np.isfinite(group_points(leds, wear)).all(-1).mean()) if len(leds) else 0.0
    radius = np.array([s.radius for s in body.segments])
    offsets = facing_offsets(leds, wear, radius, np.array([c.position for c in rig.cameras]))
    rest = pose(body, np.array([s.rest for s in body.segments])[None], np.array(body.root_at, float)[None])[1]
    if whole_body is None:  # the per-segment solve would guess; a partial garment's guess is the rest pose
        whole_body = bool(sparse(tracker, body)) and not partial(tracker, body)
    if whole_body:
        angles, root_at = fit_garment(tracker, wear, body, leds, rate)
        hidden, points, report = _grouped(leds, wear, angles, root_at, rest, tracker, body, (names, model), rate)
        if hidden.any():  # fitted again, with the gap filler's points for the groups wholly hidden
            angles, root_at = fit_garment(tracker, wear, body, leds, rate, initial=(angles[0], root_at[0]),
                                          hidden=np.where(hidden[..., None], points[:, wear.segments], np.nan))
            _, points, report = _grouped(leds, wear, angles, root_at, rest, tracker, body, (names, model), rate)
        angles, warnings = _held(body, angles)
        groups = group_points(leds, wear, world_offsets(pose(body, angles, root_at)[0], wear))  # for reports
    else:
        for k in range(max(passes, 1)):
            groups = group_points(leds, wear, offsets)
            cutoff = tracker.lowpass if k == max(passes, 1) - 1 else None  # only the last pass's points are kept
            points, report = _points(groups, rest, tracker, body, names, model, rate, cutoff)
            angles, root_at, warnings = _solve(body, points)
            offsets = world_offsets(pose(body, angles, root_at)[0], wear)
    notes = tuple(warnings) + ((report.summary(),) if report.unfilled else ())
    return Processed(np.arange(len(codes)) / rate, points, angles, root_at, rate, lost, seen, report, notes, groups)


def _grouped(leds: np.ndarray, wear: Layout, angles: np.ndarray, root_at: np.ndarray, rest: np.ndarray,
             tracker: Tracker, body: Body, known: tuple[tuple[str, ...], Anatomy],
             rate: float) -> tuple[np.ndarray, np.ndarray, FillReport]:
    """The groups' points under a fitted pose, as the per-segment path would be given them: (F, G) where a
    group had no LED seen, (F, S, 3) the points filtered, derived and filled, and the fill report."""
    groups = group_points(leds, wear, world_offsets(pose(body, angles, root_at)[0], wear))
    points, report = _points(groups, rest, tracker, body, *known, rate, tracker.lowpass)
    return ~np.isfinite(groups).all(-1), points, report


def _points(groups: np.ndarray, rest: np.ndarray, tracker: Tracker, body: Body, names: tuple[str, ...],
            model: Anatomy, rate: float, cutoff: float | None) -> tuple[np.ndarray, FillReport]:
    """Group points to the solver's input: filtered (below `cutoff` Hz), derived points added, gaps filled."""
    if cutoff is not None:
        groups = lowpass_offline(groups, rate, min(cutoff, 0.45 * rate))
    full = np.full((len(groups), len(body.segments), 3), np.nan)
    full[:, [g.segment for g in tracker.groups]] = groups
    for d in tracker.derived:  # mid(a, b) is the one derivation
        full[:, d.segment] = derived_mid(full[:, d.args[0]], full[:, d.args[1]], rest[0, list(d.args)],
                                         rest[0, d.segment])
    columns = [body.index(n) for n in names]
    filled, report = fill_gaps(full[:, columns], rate, names, model)
    full[:, columns] = filled
    return _coincident(full, body), report


def derived_mid(a: np.ndarray, b: np.ndarray, rest_ab: np.ndarray, rest_point: np.ndarray) -> np.ndarray:
    """`mid(a, b)` corrected by where the body puts the segment's joint from that midpoint: std.human's
    hip joints are 8 cm below its center hip. The rest pose's offset is turned with the line a-b
    (the shortest turn taking the rest line onto the measured one). Two points cannot tell how far
    the body has turned about their line, so that turn is taken as at rest: a pelvis tilted 10
    degrees puts the center hip 14 mm off. A group on the segment itself (a belt) has no such
    error (docs/solving-takes.md)."""
    was = unit(rest_ab[0] - rest_ab[1], np.nan)
    offset = rest_point - (rest_ab[0] + rest_ab[1]) / 2
    return midpoint(a, b) + _turn(offset, was, unit(a - b, np.nan))


def _turn(v: np.ndarray, was: np.ndarray, now: np.ndarray) -> np.ndarray:
    """v turned by the shortest rotation taking unit vector `was` onto unit vectors `now` (..., 3)."""
    axis = np.cross(was, now)
    sin, cos = np.linalg.norm(axis, axis=-1, keepdims=True), (now * was).sum(-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(sin > 1e-12, axis / sin, 0.0)
    return v * cos + np.cross(k, v) * sin + k * (k * v).sum(-1, keepdims=True) * (1 - cos)


def _coincident(points: np.ndarray, body: Body) -> np.ndarray:
    """A zero-length segment ends where it starts: its point is its parent's, so the root's place comes
    from the center hip's (std.human's root -> center_hip, both of length 0)."""
    for s in reversed(range(len(body.segments))):
        p = body.segments[s].parent
        if p >= 0 and body.segments[s].length == 0:
            points[:, p] = np.where(np.isfinite(points[:, p]), points[:, p], points[:, s])
    for s, seg in enumerate(body.segments):
        if seg.parent >= 0 and seg.length == 0:
            points[:, s] = np.where(np.isfinite(points[:, s]), points[:, s], points[:, seg.parent])
    return points


def _solve(body: Body, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Solve, then hold every angle to its limit. Noise keeps a straight knee or a locked twist a
    hair outside its range on most frames; only what moved more than NOTICE is worth a warning."""
    solution = solve(body, points)
    angles, warnings = _held(body, solution.angles)
    return angles, solution.root_at, warnings


def _held(body: Body, solved: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """`solved` held to the body's limits, with a warning if a frame moved further than NOTICE."""
    angles, _, _ = hold_limits(solved, body)
    moved = np.abs(np.angle(np.exp(1j * (angles - solved)))).max(axis=(1, 2))
    warnings = []
    if (moved > NOTICE).any():
        warnings.append(f"{int((moved > NOTICE).sum())} of {len(angles)} frames were held to the joint limits by "
                        f"more than {np.degrees(NOTICE):.0f} degrees (at most {np.degrees(moved.max()):.1f})")
    return angles, warnings


def group_residuals(out: Processed, tracker: Tracker, body: Body) -> np.ndarray:
    """(F, G) metres from each LED group's measured point to its segment's distal joint in the solved
    pose (forward kinematics of the solved angles), NaN where the group was unseen: how far the figure
    `solve` wrote is from what the cameras saw, filtering and solving errors together (docs/solving-takes.md)."""
    distal = pose(body, out.angles, out.root_at)[1][:, [g.segment for g in tracker.groups]]
    return np.linalg.norm(out.observed - distal, axis=-1)


def named_tracker(program: Program, name: str) -> tuple[Tracker, Body]:
    """Tracker `name` of a compiled program, and the class it is written for (`solve`, `record` and
    `simulate --tracker` look trackers up alike); PipelineError naming the ones there are."""
    tracker = next((t for t in program.trackers if t.name == name), None)
    if tracker is None:
        names = [t.name for t in program.trackers]
        hint = did_you_mean(name, names) or (f"trackers: {', '.join(names)}" if names else "declare one")
        raise PipelineError(f"no tracker `{name}`; {hint}")
    return tracker, next(b for b in program.bodies if b.name == tracker.class_name)


def species_body(program: Program, body: Body, species: str | None) -> Body:
    """`species`' body when it is one of `body`'s class (a subject `calibrate-subject` fitted), else
    `body`; PipelineError naming the ones there are."""
    if species is None:
        return body
    found = next((b for b in program.bodies if b.name == species), None)
    if found is None or body.class_name not in found.lineage:
        names = [b.name for b in program.bodies if body.class_name in b.lineage]
        hint = did_you_mean(species, names) or f"bodies of {body.class_name}: {', '.join(names)}"
        raise PipelineError(f"no species `{species}` of {body.class_name}; {hint}")
    return found


def read_rig(tracker: Tracker) -> Rig:
    """The tracker's `calibration`, relative to the file that declares the tracker."""
    if not tracker.calibration:
        raise PipelineError(f"tracker `{tracker.name}` has no `calibration \"rig.json\"`")
    path = Path(tracker.path).parent / tracker.calibration
    try:
        return load_rig(path)
    except (OSError, RigError) as exc:
        raise PipelineError(f"tracker `{tracker.name}`: {exc}") from None


def process_take(path: Path | str, tracker: Tracker, body: Body, rig: Rig | None = None) -> Processed:
    """A recorded `.mtake` through the whole pipeline (`marionette solve`, `take ... via TRACKER`)."""
    from dataclasses import replace

    from marionette_lang.tracking.wire.mtake import MtakeError, read_mtake
    from marionette_lang.tracking.wire.sync import recorded_at

    try:
        take = read_mtake(path)
        at, unread = recorded_at(take.header, str(path))
    except MtakeError as exc:
        raise PipelineError(str(exc)) from None
    codes, _, lost = regular(take.frames)
    rate = tracker.rate or float(take.header.get("rate") or 0) or _rate_from_times(take.frames)
    out = replace(process(codes, rate, tracker, body, rig or read_rig(tracker), lost=lost), recorded_at=at)
    if unread:
        out = _with_warning(out, f"{path}: {unread}")
    if take.report.problem:
        return _with_warning(out, f"{path}: read up to the damage ({take.report.problem})")
    return out


def solved_take(out: Processed, tracker: Tracker, body: Body, source: str) -> Take:
    """The angles take `solve` writes, at the take's own rate: every segment, or for a garment of part
    of the body (one that places no root) only the segments it binds, so `take "arms.npz"` over a
    walk drives only the arms, as the `.mtake` via the tracker does."""
    from marionette_lang.compiler.tracked_take import driven_segments
    from marionette_lang.core.take import Take

    drives = list(driven_segments(tracker, body)) if partial(tracker, body) else list(range(len(body.names)))
    return Take("angles", out.rate, tuple(body.names[s] for s in drives), body.class_name, out.angles[:, drives],
                out.root_at, source=source, meta={"lost_frames": str(out.lost), "seen": f"{out.seen:.3f}"})


def _rate_from_times(batch: FrameBatch) -> float:
    step = np.diff(batch.time_us.astype(np.float64)) / np.maximum(np.diff(batch.number.astype(np.float64)), 1)
    step = step[step > 0]
    if not len(step):
        raise PipelineError("the take's rate is unknown: give the tracker a `rate`")
    return float(1e6 / np.median(step))


def _with_warning(out: Processed, text: str) -> Processed:
    from dataclasses import replace

    return replace(out, warnings=(*out.warnings, text))
