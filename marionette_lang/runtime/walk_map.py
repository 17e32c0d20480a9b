"""The thesis's mapping of the walker's 13 points onto a body (chapter 5, figure 17).

Each walker joint is paired with the segment whose distal end it is; the center hip and the
top of the spine are made along the walker's spine; the points are scaled into the figure's
dimensions; the solver (`runtime.solve`) then walks the tree to angles. Scaling keeps the
walker's directions and the figure's lengths, built outward from the center hip, so every
target lies exactly one segment length from its parent's. Three parts keep the figure whole
instead: its pelvis and shoulder girdle keep their rest shape (std.human's hip links are fixed
and its clavicles rest at the end of their range), the pelvis tipped forward as a standing one
is (std.human's hips extend little past straight), and its legs reach the walker's footprints,
in metres, so the step survives and no foot slides. docs/walk.md gives the rules for users.
"""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import Body
from marionette_lang.runtime.evaluate import joint_of_segment
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.runtime.vectors import unit
from marionette_lang.runtime.walk import MAX_REACH, WALK_POINTS

WALK_SEGMENTS: dict[str, str] = {
    "head": "head",
    "left_shoulder": "left_clavicle", "right_shoulder": "right_clavicle",
    "left_elbow": "left_arm", "right_elbow": "right_arm",
    "left_wrist": "left_forearm", "right_wrist": "right_forearm",
    "left_hip": "left_hip", "right_hip": "right_hip",
    "left_knee": "left_thigh", "right_knee": "right_thigh",
    "left_ankle": "left_leg", "right_ankle": "right_leg",
}
# Every segment the mapping places, with the parent it assumes (std.human's tree).
PARENTS: dict[str, str] = {
    "center_hip": "root", "left_hip": "center_hip", "right_hip": "center_hip",
    "left_thigh": "left_hip", "right_thigh": "right_hip", "left_leg": "left_thigh", "right_leg": "right_thigh",
    "spine_lumbar": "center_hip", "spine_thoracic": "spine_lumbar", "neck": "spine_thoracic", "head": "neck",
    "left_clavicle": "spine_thoracic", "right_clavicle": "spine_thoracic",
    "left_arm": "left_clavicle", "right_arm": "right_clavicle",
    "left_forearm": "left_arm", "right_forearm": "right_arm",
}
SPINE = ("spine_lumbar", "spine_thoracic", "neck")  # laid along the walker's spine
PELVIS = ("left_hip", "right_hip")  # rigid with the center hip
GIRDLE = ("left_clavicle", "right_clavicle")  # rigid with the top of the spine
SIDES = ("left", "right")
PELVIC_TILT = np.radians(12.0)  # the pelvis tips forward of the spine by this, as a standing pelvis does
_P = {name: i for i, name in enumerate(WALK_POINTS)}


def missing_segments(body: Body) -> list[str]:
    """Segments the mapping needs that the body lacks, in the order it needs them. A segment that
    hangs from another parent than std.human's counts as missing too: the mapping builds each
    chain outward along std.human's tree."""
    parent = {s.name: (body.segments[s.parent].name if s.parent >= 0 else "") for s in body.segments}
    return [name for name, up in PARENTS.items() if parent.get(name) != up]


def figure_torso(body: Body) -> float:
    """The body's torso as the walker measures it (hip-joint line to shoulder line, rest pose):
    a walk with this `torso` has the figure's own proportions (0.4666 m for std.human)."""
    rest = rest_distal(body)
    hips, shoulders = _mid(rest, body, PELVIS), _mid(rest, body, GIRDLE)
    return float(np.linalg.norm(shoulders - hips))


def rest_distal(body: Body) -> np.ndarray:
    """(S, 3) every segment's distal point in the rest pose, skeleton space."""
    skel = skeleton(body)
    rest = np.array([[s.rest for s in body.segments]])
    local = local_transforms(skel, joint_angles(skel, rest), np.array([body.root_at]))
    frames = world_transforms(skel, local)[0][joint_of_segment(skel)]
    return frames[:, :3, 3] + skel.lengths[:, None] * frames[:, :3, 2]


def walk_targets(body: Body, points: np.ndarray) -> np.ndarray:
    """(F, S, 3) skeleton-space distal points for every segment of `body` from the walker's
    (F, 13, 3) points; NaN where the walker does not see (hands, feet, anything else)."""
    missing = missing_segments(body)
    if missing:
        raise ValueError(f"body `{body.name}` lacks segments the walk needs (in std.human's tree): "
                         f"{', '.join(missing)}")
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[1:] != (len(WALK_POINTS), 3):
        raise ValueError(f"walk points must be (frames, {len(WALK_POINTS)}, 3), not {pts.shape}")
    rest = rest_distal(body)
    seg = {s.name: i for i, s in enumerate(body.segments)}
    hips_w = _mid(pts, None, ("left_hip", "right_hip"))
    shoulders_w = _mid(pts, None, ("left_shoulder", "right_shoulder"))
    spine = unit(shoulders_w - hips_w)
    hips_r, shoulders_r = _mid(rest, body, PELVIS), _mid(rest, body, GIRDLE)
    spine_r = unit(shoulders_r - hips_r)
    centre_r = rest[seg["center_hip"]]
    # The thesis's center hip: along the walker's spine, where the figure's lies along its own.
    rise = shoulders_r - hips_r
    along = float(np.dot(centre_r - hips_r, rise) / np.dot(rise, rise)) if np.dot(rise, rise) > 0 else 0.0
    centre = hips_w + along * (shoulders_w - hips_w)
    pelvis = _tilt(_frame(_side(pts, "hip"), spine)) @ _frame(_vec(rest, seg, PELVIS), spine_r).T
    girdle = _frame(_side(pts, "shoulder"), spine, square=True) @ _frame(_vec(rest, seg, GIRDLE), spine_r,
                                                                           square=True).T
    legs = _legs(body, pts, rest, seg, pelvis, centre)
    out = np.full((len(pts), len(body.segments), 3), np.nan)
    for i, s in enumerate(body.segments):
        if s.parent < 0:
            out[:, i] = legs["centre"]
            continue
        start = out[:, s.parent]
        if s.name in legs:
            out[:, i] = legs[s.name]
        elif s.length == 0:
            out[:, i] = start
        elif s.name in PELVIS or s.name in GIRDLE:
            turn = pelvis if s.name in PELVIS else girdle
            out[:, i] = start + turn @ (rest[i] - rest[s.parent])
        elif s.name in SPINE:
            out[:, i] = start + s.length * spine
        elif s.name == "head":
            out[:, i] = start + s.length * unit(pts[:, _P["head"]] - shoulders_w)
        elif s.name.endswith(("_arm", "_forearm")):
            side, part = s.name.split("_", 1)
            near, far = ("shoulder", "elbow") if part == "arm" else ("elbow", "wrist")
            out[:, i] = start + s.length * unit(pts[:, _P[f"{side}_{far}"]] - pts[:, _P[f"{side}_{near}"]])
    return out


def _legs(body: Body, pts: np.ndarray, rest: np.ndarray, seg: dict[str, int], pelvis: np.ndarray,
          centre_w: np.ndarray) -> dict[str, np.ndarray]:
    """The center hip and both legs, placed so the feet stand on the walker's footprints.

    Horizontally everything stays in metres: the center hip follows the walker's, each ankle
    the walker's ankle. Heights are scaled by the ratio of leg lengths above each one's ground
    contact (the lowest ankle height of the walk; the figure's rest ankle height), and the
    center hip rises or sinks so that the supporting leg (the walker's lower ankle) keeps the
    walker's hip-to-ankle distance as a fraction of its length. The knee bends in the plane
    the walker's knee does.
    """
    frames = len(pts)
    ground_w = float(np.min(pts[:, [_P["left_ankle"], _P["right_ankle"]], 2]))
    centre_r = rest[seg["center_hip"]]
    hip, ankle, length, ratio, offset = {}, {}, {}, {}, {}
    for side in SIDES:
        h, k, a = (pts[:, _P[f"{side}_{j}"]] for j in ("hip", "knee", "ankle"))
        walker_leg = float(np.median(np.linalg.norm(k - h, axis=1) + np.linalg.norm(a - k, axis=1)))
        thigh, leg = body.segments[seg[f"{side}_thigh"]].length, body.segments[seg[f"{side}_leg"]].length
        length[side] = thigh + leg
        ground = rest[seg[f"{side}_leg"], 2]
        ankle[side] = np.concatenate([a[:, :2], ground + (a[:, 2:] - ground_w) * length[side] / walker_leg], axis=1)
        ratio[side] = np.linalg.norm(a - h, axis=1) / walker_leg
        offset[side] = pelvis @ (rest[seg[f"{side}_hip"]] - centre_r)
    lower = (pts[:, _P["left_ankle"], 2] <= pts[:, _P["right_ankle"], 2])[:, None]
    foot, lift = np.where(lower, ankle["left"], ankle["right"]), np.where(lower, offset["left"], offset["right"])
    reach = np.where(lower[:, 0], ratio["left"] * length["left"], ratio["right"] * length["right"])
    flat = np.linalg.norm(centre_w[:, :2] + lift[:, :2] - foot[:, :2], axis=1)
    rise = np.sqrt(np.maximum(reach * reach - flat * flat, 0.0))
    centre = np.concatenate([centre_w[:, :2], (foot[:, 2] + rise - lift[:, 2])[:, None]], axis=1)
    out = {"centre": centre}
    for side in SIDES:
        hip[side] = centre + offset[side]
        h, k, a = (pts[:, _P[f"{side}_{j}"]] for j in ("hip", "knee", "ankle"))
        bend = _across(k - h, unit(a - h))
        thigh, leg = body.segments[seg[f"{side}_thigh"]].length, body.segments[seg[f"{side}_leg"]].length
        gap = ankle[side] - hip[side]
        dist = np.minimum(np.linalg.norm(gap, axis=1), MAX_REACH * (thigh + leg))
        aim = unit(gap)
        plane = _across(bend, aim)
        plane = np.where(np.linalg.norm(plane, axis=1, keepdims=True) > 1e-9, plane, pelvis[:, :, 0])
        plane = unit(plane)
        cos = np.clip(_ratio(thigh**2 + dist**2 - leg**2, 2.0 * thigh * dist, 1.0), -1.0, 1.0)
        out[f"{side}_thigh"] = hip[side] + thigh * (cos[:, None] * aim + np.sqrt(1.0 - cos * cos)[:, None] * plane)
        out[f"{side}_leg"] = hip[side] + dist[:, None] * aim
    assert all(v.shape == (frames, 3) for v in out.values())
    return out


def _frame(ends: np.ndarray, spine: np.ndarray, square: bool = False) -> np.ndarray:
    """(..., 3, 3) a girdle's axes as columns: y from its right end to its left, z along the spine
    made square to y (or, `square`, z the spine itself and y made square to it), x = y cross z."""
    if square:
        z = spine
        y = unit(_across(ends, z))
    else:
        y = unit(ends)
        z = unit(_across(spine, y))
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _tilt(frame: np.ndarray) -> np.ndarray:
    """The pelvis frame tipped forward about its y axis (the hip line) by PELVIC_TILT."""
    c, s = np.cos(PELVIC_TILT), np.sin(PELVIC_TILT)
    x, y, z = frame[..., 0], frame[..., 1], frame[..., 2]
    return np.stack([c * x - s * z, y, c * z + s * x], axis=-1)


def _across(v: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """The part of v perpendicular to the unit vector(s) `direction`."""
    return v - np.sum(v * direction, axis=-1, keepdims=True) * direction


def _ratio(a: np.ndarray, b: np.ndarray, fallback: float) -> np.ndarray:
    """a / b, and `fallback` where b is 0, so zero-length links divide by nothing."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return np.divide(a, b, out=np.full(a.shape, fallback), where=b != 0)


def _side(pts: np.ndarray, joint: str) -> np.ndarray:
    """Walker points: left minus right of a joint pair."""
    return pts[:, _P[f"left_{joint}"]] - pts[:, _P[f"right_{joint}"]]


def _vec(rest: np.ndarray, seg: dict[str, int], pair: tuple[str, str]) -> np.ndarray:
    return rest[seg[pair[0]]] - rest[seg[pair[1]]]


def _mid(pts: np.ndarray, body: Body | None, pair: tuple[str, str]) -> np.ndarray:
    """The midpoint of two walker points (body None) or of two segments' rest distal points."""
    if body is None:
        return 0.5 * (pts[:, _P[pair[0]]] + pts[:, _P[pair[1]]])
    return 0.5 * (pts[body.index(pair[0])] + pts[body.index(pair[1])])
