"""Where a scene camera is at every frame: fixed, aiming at a figure, following one, or framing
the whole motion (issue 17; docs/language.md, "Cameras").

Pure numpy over frames: `roots` maps a figure's name to its (F, 3) world root positions over the
scene's frames, `motion` is the (lo, hi) box of every figure's whole motion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from marionette_lang.core.ir import Camera, Figure, Scene

FIT_MARGIN = 1.08  # `frame all` leaves this much room around the motion's box (8%)
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class CameraPath:
    """A camera's eye and target at every scene frame."""

    eyes: np.ndarray  # (F, 3)
    targets: np.ndarray  # (F, 3)


def vertical_fov(camera: Camera) -> float:
    """The thesis's viewbox: SIZE is the window height at distance NEAR; radians."""
    return 2.0 * math.atan(camera.size / 2.0 / camera.near)


def motion_box(points: np.ndarray, pad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The (lo, hi) corners of the box around (..., 3) points, grown by `pad` on every side;
    the unit box at the origin's floor when there are none."""
    flat = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not len(flat):
        return np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0])
    return flat.min(0) - pad, flat.max(0) + pad


def view_basis(forward: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up), unit and orthogonal, for a view along `forward` with world +Z up."""
    f = forward / np.linalg.norm(forward)
    up = _UP if abs(f[2]) < 0.999999 else np.array([0.0, 1.0, 0.0])
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    return f, right, np.cross(right, f)


def fit_view(forward: np.ndarray, lo: np.ndarray, hi: np.ndarray, fov: float, aspect: float,
             margin: float = FIT_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """(eye, target) looking along `forward` at the box's centre from the nearest distance at which
    all eight corners of the box lie inside a perspective view of vertical field `fov` (radians)
    and width / height `aspect`, with `margin` to spare."""
    f, right, up = view_basis(np.asarray(forward, dtype=np.float64))
    centre = (lo + hi) / 2.0
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - centre
    tan_v = math.tan(fov / 2.0) / margin
    tan_h = tan_v * aspect
    depth = corners @ f
    # a corner at (x, y, depth) from the centre is inside when |x| <= (D + depth) tan_h, likewise y
    need = np.maximum(np.abs(corners @ right) / tan_h, np.abs(corners @ up) / tan_v) - depth
    distance = max(float(need.max()), 1e-3)
    return centre - distance * f, centre


def camera_path(camera: Camera, frame_count: int, roots: Mapping[str, np.ndarray],
                motion: tuple[np.ndarray, np.ndarray], aspect: float) -> CameraPath:
    """The camera's eye and target at each of the scene's `frame_count` frames."""
    eye, target = np.asarray(camera.eye, dtype=np.float64), np.asarray(camera.target, dtype=np.float64)
    if camera.origin is not None:
        start = roots[camera.origin][0]
        eye, target = eye + start, target + start
    if camera.frame_all:
        eye, target = fit_view(target - eye, motion[0], motion[1], vertical_fov(camera), aspect)
    eyes = np.broadcast_to(eye, (frame_count, 3)).copy()
    targets = np.broadcast_to(target, (frame_count, 3)).copy()
    if camera.follow is not None:
        moved = roots[camera.follow] - roots[camera.follow][0]
        eyes += moved
        targets += moved
    if camera.aim is not None:
        targets = np.array(roots[camera.aim], dtype=np.float64)
    return CameraPath(eyes, targets)


def look_at_matrices(eyes: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(F, 4, 4) camera-to-world transforms (column vectors) looking down -Z with +Y up, world +Z
    up, as USD cameras do; a target on the eye keeps the frame before's direction (or looks along +X)."""
    back = eyes - targets
    length = np.linalg.norm(back, axis=1)
    for i in np.flatnonzero(length < 1e-9):
        back[i] = back[i - 1] if i else np.array([-1.0, 0.0, 0.0])
        length[i] = np.linalg.norm(back[i])
    back = back / length[:, None]
    up = np.where(np.abs(back[:, 2:3]) < 0.999999, _UP, np.array([0.0, 1.0, 0.0]))
    right = np.cross(up, back)
    right /= np.linalg.norm(right, axis=1)[:, None]
    m = np.zeros((len(eyes), 4, 4))
    m[:, :3, 0], m[:, :3, 1], m[:, :3, 2], m[:, :3, 3] = right, np.cross(back, right), back, eyes
    m[:, 3, 3] = 1.0
    return m


def figures_motion(figures: Sequence[Figure], worlds: Sequence[np.ndarray]
                   ) -> tuple[dict[str, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Each figure's (F, 3) root positions, and the box of all their joints over all frames grown
    by the largest segment radius (so the flesh of a cloud fits too), from (F, J, 4, 4) world transforms."""
    roots = {f.name: w[:, 0, :3, 3] for f, w in zip(figures, worlds, strict=True)}
    pad = max((s.radius for f in figures for s in f.body.segments), default=0.0)
    joints = [w[:, :, :3, 3] for w in worlds]
    return roots, motion_box(np.concatenate([j.reshape(-1, 3) for j in joints]) if joints else np.zeros((0, 3)), pad)


def scene_camera_path(scene: Scene, camera: Camera, aspect: float) -> CameraPath:
    """`camera_path` for a camera of `scene`, its figures posed over the scene's frames."""
    from marionette_lang.runtime.evaluate import pose_figure

    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    count = len(frames)
    if camera.fixed:
        return camera_path(camera, count, {}, motion_box(np.zeros((0, 3))), aspect)
    worlds = []
    for figure in scene.figures:
        posed = pose_figure(figure, frames)
        worlds.append(posed.placement @ posed.transforms)
    roots, box = figures_motion(scene.figures, worlds)
    return camera_path(camera, count, roots, box, aspect)
