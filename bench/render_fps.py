"""Row (3c), issue 3 row (c): offscreen render frames per second at 640x480 for a 100,000-point cloud.

Subject: `marionette render`'s own path, frame by frame, as `preview/render.py` runs it: one
`SceneView` (ground grid and the cloud figure) on `offscreen_plotter(640, 480)`, and per frame
`show(frame)` (posing the 100,000 points into the mesh), `plotter.render()` and the
screenshot read back to a numpy array. Image encoding is not in the timed loop (it is the
same for any renderer and is reported on its own below).

Floor: PyVista drawing the same 100,000 points, static (posed once at frame 0, same colours,
point size, camera, plotter size and settings), with no animation work: per frame only
`plotter.render()` and the same screenshot.

The two alternate, batch after batch, and the medians of the batches are compared. Target:
at least 15 frames per second, and the subject within 1.5x the floor's time per frame.
"""

from __future__ import annotations

import gc
import time

import numpy as np

from bench.timing import Row, Timing, fmt_s, work_dir

WIDTH, HEIGHT = 640, 480
POINTS = 100_000
FRAMES_PER_BATCH = 6
BATCHES = 30
MIN_FPS = 15.0
MAX_RATIO = 1.5

SOURCE = f"""marionette 1
use std.human

pose arm_up for human {{
  left_arm      x 10deg  y -20deg
  left_forearm  y -60deg
}}

pose crouch for human {{
  left_thigh  y -40deg
  left_leg    y 60deg
  right_thigh y -40deg
  right_leg   y 60deg
  spine_lumbar y -20deg
}}

script move for human {{
  fps 30
  key rest    then 14
  key arm_up  then 14
  key crouch  then 14
  key rest
}}

scene cloud100k {{
  fps 30
  frames 0..59
  style cloud {{ points {POINTS} seed 7 }}
  figure alice : female_50 {{
    at 0m 0m 0m
    play move from 0
  }}
  camera front {{ from 3.2m 1.8m 1.3m look at 0m 0m 0.9m }}
}}
"""


def _scene():  # type: ignore[no-untyped-def]
    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics

    path = work_dir("render") / "cloud100k.mar"
    if not path.exists() or path.read_text(encoding="utf-8") != SOURCE:
        path.write_text(SOURCE, encoding="utf-8")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None, "\n".join(diags.render(d) for d in diags.items)
    return program.scene("cloud100k")


def run() -> Row:
    import pyvista as pv

    from marionette_lang.preview.images import write_image
    from marionette_lang.preview.view import POINT_SIZE, SceneView, offscreen_plotter

    scene = _scene()
    frames = list(range(scene.start, scene.end + 1))

    subject_plotter = offscreen_plotter(WIDTH, HEIGHT)
    view = SceneView(subject_plotter, scene, style="cloud")
    figure = view.figures[0]
    assert figure.mesh.n_points == POINTS, figure.mesh.n_points

    floor_plotter = offscreen_plotter(WIDTH, HEIGHT)
    floor_plotter.set_background(subject_plotter.background_color)
    static = pv.PolyData(np.asarray(figure.points_at(0), dtype=np.float32))
    static.point_data["rgb"] = np.asarray(figure.mesh.point_data["rgb"])
    floor_plotter.add_mesh(static, scalars="rgb", rgb=True, point_size=POINT_SIZE, style="points", lighting=False)
    floor_plotter.camera_position = subject_plotter.camera_position
    floor_plotter.camera.view_angle = subject_plotter.camera.view_angle
    floor_plotter.camera.clipping_range = subject_plotter.camera.clipping_range

    position = [0]

    def subject_frame() -> np.ndarray:
        frame = frames[position[0] % len(frames)]
        position[0] += 1
        view.show(frame)
        subject_plotter.render()
        return subject_plotter.screenshot(return_img=True)

    def floor_frame() -> np.ndarray:
        floor_plotter.render()
        return floor_plotter.screenshot(return_img=True)

    # Checks: the subject really animates (posed points are the runtime's, frames differ),
    # the floor really is static, and both draw the figure.
    view.show(frames[0])
    subject_plotter.render()
    first = subject_plotter.screenshot(return_img=True)
    view.show(frames[len(frames) // 2])
    np.testing.assert_allclose(np.asarray(figure.mesh.points), figure.points_at(len(frames) // 2), atol=1e-5)
    subject_plotter.render()
    middle = subject_plotter.screenshot(return_img=True)
    moved = float(np.mean(np.any(first != middle, axis=2)))
    assert moved > 0.001, "the subject's frames do not change"
    a, b = floor_frame(), floor_frame()
    assert np.array_equal(a, b), "the floor's frames change"
    background = np.array(a[0, 0])
    floor_figure = float(np.mean(np.any(a != background, axis=2)))
    assert floor_figure > 0.01, "the floor draws nothing"

    def batch(fn) -> float:  # type: ignore[no-untyped-def]
        gc.collect()
        start = time.perf_counter()
        for _ in range(FRAMES_PER_BATCH):
            fn()
        return (time.perf_counter() - start) / FRAMES_PER_BATCH

    batch(subject_frame)  # warm-up
    batch(floor_frame)
    subject_s, floor_s = [], []
    for _ in range(BATCHES):
        subject_s.append(batch(subject_frame))
        floor_s.append(batch(floor_frame))
    subject_t, floor_t = Timing(tuple(subject_s)), Timing(tuple(floor_s))

    # Not timed in the row: the rest of a frame's work in `marionette render`.
    pose_s = []
    for frame in frames:
        start = time.perf_counter()
        view.show(frame)
        pose_s.append(time.perf_counter() - start)
    pixels = np.asarray(first)[:, :, :3]
    out = work_dir("render")
    encode: dict[str, float] = {}
    for ext in (".png", ".exr", ".jpg"):
        samples = []
        for _ in range(5):
            start = time.perf_counter()
            write_image(out / f"frame{ext}", pixels)
            samples.append(time.perf_counter() - start)
        encode[ext] = float(np.median(samples))
    subject_plotter.close()
    floor_plotter.close()

    fps = 1.0 / subject_t.median
    ratio = subject_t.median / floor_t.median
    passed = fps >= MIN_FPS and ratio <= MAX_RATIO
    def spread(samples: list[float]) -> str:
        q1, q3 = np.percentile(samples, [25, 75])
        return f"quartiles {1 / q3:.1f}..{1 / q1:.1f} frames/s, slowest {1 / max(samples):.1f}"

    details = [
        f"Scene: one std.human figure (female_50) drawn as a cloud of {POINTS:,} points, 60 frames of a "
        f"three-key script, the ground grid, a `from ... look at` camera; {WIDTH}x{HEIGHT}, multisampling off "
        "(as `marionette render` renders), VTK's EGL window with no display.",
        f"Render path (show + render + screenshot): median {fmt_s(subject_t.median)} a frame, "
        f"{fps:.1f} frames/s over {BATCHES} batches of {FRAMES_PER_BATCH} frames ({spread(subject_s)}).",
        f"Floor (static points, render + screenshot): median {fmt_s(floor_t.median)} a frame, "
        f"{1 / floor_t.median:.1f} frames/s ({spread(floor_s)}); the two alternate batch by batch.",
        f"Posing alone (`show`: 100,000 points into the mesh's float32 buffer): median "
        f"{fmt_s(float(np.median(pose_s)))} a frame.",
        "Writing one 640x480 frame (`write_image`: encode, temporary file, rename), not in the timed path: "
        + ", ".join(f"{ext} {fmt_s(t)}" for ext, t in encode.items()) + ".",
        f"Checked: posed mesh points equal the runtime's to 1e-5 m; {moved:.1%} of pixels change between "
        f"frames 0 and 30; the floor's frames are identical and {floor_figure:.1%} of its pixels are figure.",
        "For scale, the thesis (1983): stick figures took about one second for two frames, and the cloud "
        "person one to two minutes a frame.",
    ]
    return Row("3c", f"offscreen render, {POINTS:,}-point cloud at {WIDTH}x{HEIGHT}",
               "render path (pose + show + render + read back)", "PyVista static points (render + read back)",
               subject_t, floor_t, "render / floor", ratio, f"<= {MAX_RATIO}x and >= {MIN_FPS:.0f} fps",
               passed, details)


if __name__ == "__main__":
    row = run()
    print(f"({row.key}) {row.title}: {fmt_s(row.subject_time.median)} vs {fmt_s(row.baseline_time.median)}, "
          f"{row.ratio:.2f}x, {1 / row.subject_time.median:.1f} fps: {row.verdict}")
    print("\n".join(row.details))
