"""A scene's figures as PyVista actors that `show(frame)` poses in place.

All frames are posed once up front (the runtime is vectorised over frames), so moving
the timeline only swaps point arrays; render and preview share this one view.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pyvista as pv

from marionette_lang.core.ir import Camera, Figure, Light, Scene
from marionette_lang.preview.colour import LUT_SIZE, linear_to_srgb, srgb_lut, to_bytes
from marionette_lang.runtime.axes import axes_local
from marionette_lang.runtime.camera import CameraPath, camera_path, figures_motion, fit_view, vertical_fov
from marionette_lang.runtime.evaluate import Posed, figure_cloud, figure_sticks, joint_of_segment, pose_figure
from marionette_lang.runtime.shading import lambert, light_in_joints
from marionette_lang.runtime.skinning import pose_points, runs

BACKGROUND = (0.08, 0.08, 0.1)
GRID_COLOUR = (0.35, 0.35, 0.4)
STICK_COLOUR = (0.95, 0.85, 0.3)
AXIS_COLOURS = ((110, 110, 120), (235, 64, 52), (80, 200, 90), (70, 130, 240))  # axes style: bone, x, y, z
AXIS_WIDTH = 2.0
POINT_SIZE = 2.0  # the smallest cloud point, in pixels
POINT_SCALE = 0.8  # a cloud point is this x image height / sqrt(points) pixels: 3 px for 20,000 at 480
MAX_POINT_SIZE = 12.0
LINE_WIDTH = 3.0
TRACE_COLOUR = (0.35, 0.75, 1.0)
TRACE_TICK_COLOUR = (0.75, 0.92, 1.0)
TRACE_WIDTH = 1.0
TRACE_TICK_SIZE = 3.0
AUTO_DIRECTION = (0.85, 0.45, 0.3)  # the automatic view looks from this side (as `frame all` alone does)
AUTO_FOV = 40.0
GRID_STEP = 0.5
GRID_MARGIN = 1.0  # the ground grid reaches this far beyond the motion's box
GRID_EXTENT = 3.0  # and at least this far from the origin either way


def stick_colour(figure: Figure) -> tuple[float, float, float]:
    """The sticks' sRGB colour: the style's `colour` when given (linear, as USD has it), else STICK_COLOUR."""
    given = figure.styles.stick.colour
    if given is None:
        return STICK_COLOUR
    r, g, b = linear_to_srgb(np.array(given)).tolist()
    return (r, g, b)


@dataclass
class FigureView:
    figure: Figure
    style: str
    posed: Posed
    world: np.ndarray  # (F, J, 4, 4) world transforms
    local: np.ndarray  # (N, 3) cloud points or (2S, 3) stick ends, in their joints' frames
    owner: np.ndarray  # (N,) joint of each point
    mesh: pv.PolyData
    light: Light | None = None  # a lit cloud: shaded at every pose from `normals` and `colours`
    normals: np.ndarray | None = None  # (N, 3) the cloud's normals, in their joints' frames
    colours: np.ndarray | None = None  # (N, 3) the cloud's linear colours
    _runs: list[tuple[int, int, int]] = field(init=False, repr=False)
    _local32: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._runs = runs(self.owner)
        self._local32 = np.ascontiguousarray(self.local, dtype=np.float32)
        if self.light is not None and self.normals is not None and self.colours is not None and len(self.local):
            self._normals32 = np.ascontiguousarray(self.normals, dtype=np.float32)
            # the colours times the light's, and LUT_SIZE - 1, so a lit value is a row of the table
            self._colours32 = (np.asarray(self.colours, dtype=np.float64) * np.asarray(self.light.colour)
                               * (LUT_SIZE - 1)).astype(np.float32)
            self._received = np.empty(len(self.local), dtype=np.float32)
            self._lit = np.empty((len(self.local), 3), dtype=np.float32)
            self._index = np.empty((len(self.local), 3), dtype=np.int32)
            self._lut = srgb_lut()
        else:
            self.light = None

    def shade(self, index: int) -> None:
        """Light the cloud as posed at frame index `index` (Lambert in linear light, runtime.shading),
        writing its sRGB bytes into the mesh's colour array in place, through an encoding table
        (every lit value lies in 0..1: colours, the light's colour and what a point receives do)."""
        if self.light is None:
            return
        received = lambert(self._normals32, self._runs, light_in_joints(self.world[index], self.light), self.light,
                           out=self._received)
        np.multiply(self._colours32, received[:, None], out=self._lit)
        self._lit += 0.5
        np.copyto(self._index, self._lit, casting="unsafe")
        np.take(self._lut, self._index, out=np.asarray(self.mesh.point_data["rgb"]))
        self.mesh.GetPointData().GetArray("rgb").Modified()


    def points_at(self, index: int) -> np.ndarray:
        return pose_points(self.local, self.owner, self.world[index])

    def pose_mesh(self, index: int) -> None:
        """Pose the mesh at frame index `index`, writing into its own float32 point buffer
        (no new VTK array per frame: the renderer only re-uploads the points)."""
        if not self._runs:  # an empty figure (`points 0`): nothing to pose
            return
        out = np.asarray(self.mesh.points)
        m = self.world[index].astype(np.float32)
        for start, stop, j in self._runs:
            np.matmul(self._local32[start:stop], m[j, :3, :3].T, out=out[start:stop])
            out[start:stop] += m[j, :3, 3]
        self.mesh.GetPoints().Modified()
        self.shade(index)

    def joints_at(self, index: int) -> np.ndarray:
        """(J, 3) world joint positions at frame index `index`."""
        return self.world[index, :, :3, 3]


def _figure_view(figure: Figure, frames: np.ndarray, style: str) -> FigureView:
    posed = pose_figure(figure, frames)
    world = posed.placement @ posed.transforms
    if style == "cloud":
        cloud, owner = figure_cloud(figure, posed.skel)
        local = cloud.local
        mesh = pv.PolyData(pose_points(local, owner, world[0]).astype(np.float32))
        if len(local):  # VTK takes no empty arrays
            mesh.point_data["rgb"] = to_bytes(linear_to_srgb(cloud.colors))  # linear displayColor -> sRGB
        light = figure.styles.light
        if light.on:
            view = FigureView(figure, style, posed, world, local, owner, mesh, light, cloud.normals, cloud.colors)
            view.shade(0)
            return view
    elif style == "axes":
        ends, segments = axes_local(figure.body)
        local = ends.reshape(-1, 3)
        owner = np.repeat(joint_of_segment(posed.skel)[segments], 8)
        mesh = _lines(pose_points(local, owner, world[0]), vertices=False)
        mesh.cell_data["rgb"] = np.tile(np.array(AXIS_COLOURS, dtype=np.uint8), (len(segments), 1))
    else:
        ends, joints = figure_sticks(figure, posed.skel)
        local = ends.reshape(-1, 3)
        owner = np.repeat(joints, 2)
        mesh = _lines(pose_points(local, owner, world[0]))
    return FigureView(figure, style, posed, world, local, owner, mesh)


def _lines(ends: np.ndarray, vertices: bool = True) -> pv.PolyData:
    """A mesh of the lines between points 0-1, 2-3, ... of `ends` (float32 points, posed in place);
    with `vertices` each point is also a vertex cell (the sticks' joints drawn as dots)."""
    count = len(ends) // 2
    cells = np.column_stack([np.full(count, 2), 2 * np.arange(count), 2 * np.arange(count) + 1]).ravel()
    if not vertices:
        return pv.PolyData(ends.astype(np.float32), lines=cells)
    mesh = pv.PolyData(ends.astype(np.float32))
    mesh.lines = cells
    return mesh


def cloud_point_size(height: int, points: int) -> float:
    """The side of a cloud's points in pixels, so that its flesh fills the ellipsoids with bones
    showing through: larger for taller images and sparser clouds, on whole pixels (they land on
    whole pixels with multisampling off), at least POINT_SIZE: 3 px for 20,000 points at 480 rows,
    6 at 1080, 2 for 100,000 at 480."""
    size = round(POINT_SCALE * height / math.sqrt(max(points, 1)))
    return float(min(max(size, POINT_SIZE), MAX_POINT_SIZE))


def ground_grid(extent: float = 3.0, step: float = 0.5,
                lo: tuple[float, float] | None = None, hi: tuple[float, float] | None = None) -> pv.PolyData:
    """Lines every `step` on the floor z = 0 over x and y in lo..hi (default -extent..extent)."""
    x0, y0 = lo if lo is not None else (-extent, -extent)
    x1, y1 = hi if hi is not None else (extent, extent)
    xs = np.arange(x0, x1 + step / 2, step)
    ys = np.arange(y0, y1 + step / 2, step)
    starts = [(x, y0, 0.0) for x in xs] + [(x0, y, 0.0) for y in ys]
    ends = [(x, y1, 0.0) for x in xs] + [(x1, y, 0.0) for y in ys]
    points = np.array(starts + ends)
    n = len(starts)
    lines = np.column_stack([np.full(n, 2), np.arange(n), np.arange(n) + n]).ravel()
    return pv.PolyData(points, lines=lines)


def grid_bounds(lo: np.ndarray, hi: np.ndarray, step: float = GRID_STEP, margin: float = GRID_MARGIN,
                extent: float = GRID_EXTENT) -> tuple[tuple[float, float], tuple[float, float]]:
    """The floor grid's corners: the motion's box on the floor, `margin` wider on every side, on
    whole `step`s, and never smaller than -extent..extent (the grid a figure at the origin stands on)."""
    low = np.minimum(np.floor((lo[:2] - margin) / step) * step, -extent)
    high = np.maximum(np.ceil((hi[:2] + margin) / step) * step, extent)
    return (float(low[0]), float(low[1])), (float(high[0]), float(high[1]))


class SceneView:
    """Everything drawn for one scene; `show(frame)` poses it at a scene frame."""

    def __init__(self, plotter: pv.Plotter, scene: Scene, style: str | None = None, camera: str | None = None):
        self.plotter, self.scene = plotter, scene
        self.frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
        self.figures = [_figure_view(f, self.frames, style or f.styles.default) for f in scene.figures]
        self.camera = next((c for c in scene.cameras if c.name == camera), None) if camera else \
            (scene.cameras[0] if scene.cameras else None)
        self.frame = scene.start
        self._labels: object | None = None
        self.trace_frames: np.ndarray | None = None
        self.roots, self.motion = figures_motion([v.figure for v in self.figures], [v.world for v in self.figures])
        width, height = plotter.window_size
        self.aspect = width / height if height else 4.0 / 3.0
        self.path: CameraPath | None = None if self.camera is None else \
            camera_path(self.camera, len(self.frames), self.roots, self.motion, self.aspect)
        self.camera_moves = self.camera is not None and self.camera.moves  # re-aimed at every `show`
        plotter.set_background(BACKGROUND)
        low, high = grid_bounds(*self.motion)
        plotter.add_mesh(ground_grid(lo=low, hi=high), color=GRID_COLOUR, line_width=1, name="ground",
                         pickable=False)
        for view in self.figures:
            if view.mesh.n_points == 0:
                continue
            if view.style == "cloud":
                size = cloud_point_size(height, view.figure.styles.cloud.points)
                plotter.add_mesh(view.mesh, scalars="rgb", rgb=True, point_size=size,
                                 style="points", lighting=False, name=f"{view.figure.name}/cloud")
            elif view.style == "axes":
                plotter.add_mesh(view.mesh, scalars="rgb", rgb=True, line_width=AXIS_WIDTH, lighting=False,
                                 name=f"{view.figure.name}/axes")
            else:
                plotter.add_mesh(view.mesh, color=stick_colour(view.figure), line_width=LINE_WIDTH, lighting=False,
                                 name=f"{view.figure.name}/sticks")
        self.apply_camera()

    def use_camera(self, name: str | None) -> None:
        """Look through the scene's camera `name` (None: the automatic view) from now on, placed
        at the current frame: how `render --camera all` draws each tile of a frame."""
        self.camera = next((c for c in self.scene.cameras if c.name == name), None) if name else None
        self.path = None if self.camera is None else \
            camera_path(self.camera, len(self.frames), self.roots, self.motion, self.aspect)
        self.camera_moves = self.camera is not None and self.camera.moves
        self.apply_camera()

    def index(self, frame: int) -> int:
        return int(np.clip(frame - self.scene.start, 0, len(self.frames) - 1))

    def show(self, frame: int) -> None:
        self.frame = int(np.clip(frame, self.scene.start, self.scene.end))
        i = self.index(self.frame)
        for view in self.figures:
            view.pose_mesh(i)
        if self.camera_moves:
            self.apply_camera()
        if self._labels is not None:
            self.set_joint_labels(True)

    def set_joint_labels(self, on: bool) -> None:
        """Joint names at the joints of the current frame (the preview's `n` key)."""
        self.plotter.remove_actor("joint-labels")
        self._labels = None
        if not on:
            return
        i = self.index(self.frame)
        points = np.concatenate([v.joints_at(i) for v in self.figures]) if self.figures else np.zeros((0, 3))
        names = [p.rsplit("/", 1)[-1] for v in self.figures for p in v.posed.skel.paths]
        if len(names):
            self._labels = self.plotter.add_point_labels(points, names, font_size=10, point_size=1,
                                                         name="joint-labels", shape_opacity=0.3)

    def set_traces(self, frames: Sequence[int] | np.ndarray | None) -> None:
        """Joint trajectories (thesis figure 16, "keyframe animation with motion traces"): for
        every joint of every figure, the polyline of its world positions over `frames` (scene
        frame numbers), with a tick at each frame so the spacing of the inbetweens shows.
        Drawn under every frame shown until cleared with None."""
        self.plotter.remove_actor("traces")
        self.plotter.remove_actor("trace-ticks")
        self.trace_frames = None
        if frames is None or len(frames) == 0 or not self.figures:
            return
        self.trace_frames = np.asarray(frames, dtype=np.int64)
        rows = np.array([self.index(int(f)) for f in self.trace_frames])
        # (T, J, 3) per figure -> one point per joint and frame, joint-major
        points = np.concatenate([v.world[rows, :, :3, 3].transpose(1, 0, 2).reshape(-1, 3) for v in self.figures])
        count = len(rows)
        joints = len(points) // count
        cells = np.hstack([np.full((joints, 1), count), np.arange(joints * count).reshape(joints, count)])
        traces = pv.PolyData(points.astype(np.float32), lines=cells.ravel() if count > 1 else None)
        if count > 1:
            self.plotter.add_mesh(traces, color=TRACE_COLOUR, line_width=TRACE_WIDTH, lighting=False,
                                  name="traces", pickable=False)
        self.plotter.add_mesh(pv.PolyData(points.astype(np.float32)), color=TRACE_TICK_COLOUR, style="points",
                              point_size=TRACE_TICK_SIZE, lighting=False, name="trace-ticks", pickable=False)

    def apply_camera(self) -> None:
        """Put the plotter's camera where the scene camera is at the current frame."""
        eye, target, fov = self.camera_placement()
        cam = self.plotter.camera
        cam.position, cam.focal_point, cam.up = eye, target, (0.0, 0.0, 1.0)
        cam.view_angle = fov
        if self.camera is not None:
            cam.clipping_range = (self.camera.near, self.camera.far)
        else:
            self.plotter.reset_camera_clipping_range()

    def camera_placement(self) -> tuple[tuple[float, ...], tuple[float, ...], float]:
        """Eye, target and vertical field of view (degrees) of the scene camera at the current
        frame, or of the automatic view, which frames every figure over all its frames."""
        if self.camera is not None and self.path is not None:
            i = self.index(self.frame)
            return (tuple(self.path.eyes[i].tolist()), tuple(self.path.targets[i].tolist()),
                    fov_degrees(self.camera))
        lo, hi = self.motion
        eye, centre = fit_view(-np.array(AUTO_DIRECTION), lo, hi, math.radians(AUTO_FOV), self.aspect)
        return tuple(eye.tolist()), tuple(centre.tolist()), AUTO_FOV


def fov_degrees(camera: Camera) -> float:
    """The thesis's viewbox: SIZE is the window height at distance NEAR."""
    return math.degrees(vertical_fov(camera))


def offscreen_plotter(width: int, height: int) -> pv.Plotter:
    """A plotter that renders into memory, with no display needed.

    On Linux with no X display, VTK is asked for its EGL window straight away (it would
    otherwise try X first and print a warning before falling back). Multisampling is off:
    points and lines land on whole pixels, so frames are reproducible across drivers and
    the 100,000-point cloud renders several times faster on a software rasteriser."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    plotter = pv.Plotter(off_screen=True, window_size=(width, height))
    plotter.render_window.SetMultiSamples(0)
    return plotter
