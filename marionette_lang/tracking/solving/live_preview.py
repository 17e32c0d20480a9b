"""`marionette record --scene --preview`: the performed figure in the preview window, posed from a
`live_take.LiveTake`'s newest solve (docs/recording.md, "--preview")."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from marionette_lang.core.ir import Figure
from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
from marionette_lang.tracking.solving.live_take import LiveTake

LIVE_COLOUR = (0.35, 0.95, 0.55)  # the performed figure, apart from the scene's sticks


class LiveFigure:
    """The performed figure in a `preview.window.PreviewWindow`, posed from the newest solve on the
    window's timer, at its place in the scene, while the window plays the scene's other figures.
    A failure here is reported once and the figure stops moving; `done()` true closes the window."""

    def __init__(self, window: Any, figure: Figure, take: LiveTake, done: Callable[[], bool] = lambda: False):
        from marionette_lang.preview.view import LINE_WIDTH, POINT_SIZE, _figure_view

        self.window, self.figure, self.take, self.done = window, figure, take, done
        self.view = _figure_view(figure, np.zeros(1), figure.styles.default)
        self.placement = placement_matrix(figure.at, figure.facing)
        name, plotter = f"{figure.name}/live", window.plotter
        if self.view.mesh.n_points and self.view.style == "cloud":
            plotter.add_mesh(self.view.mesh, scalars="rgb", rgb=True, point_size=POINT_SIZE, style="points",
                             lighting=False, name=name)
        elif self.view.mesh.n_points:
            plotter.add_mesh(self.view.mesh, color=LIVE_COLOUR, line_width=LINE_WIDTH, lighting=False, name=name)
        self.label = plotter.add_text("", position="upper_right", font_size=10, color=LIVE_COLOUR, font="courier",
                                      name="live-status")
        self.shown: tuple[np.ndarray, np.ndarray, int] | None = None
        self.broken = False
        plotter.iren.add_observer("TimerEvent", self.update)

    def update(self, *_args: object) -> bool:
        """Show the newest pose if there is one; True when the figure moved."""
        if self.done():
            self.window.plotter.iren.terminate_app()
            return False
        pose = self.take.pose
        if self.broken or pose is None or pose is self.shown:
            return False
        try:
            angles, root_at, number = pose
            skel = self.view.posed.skel
            local = local_transforms(skel, joint_angles(skel, angles[None]), root_at[None])
            self.view.world = world_transforms(skel, local, self.placement)
            self.view.pose_mesh(0)
            self.label.set_text("upper_right", f"{self.figure.name}: live, frame {number}")
            self.shown = pose
            self.window.plotter.render()
        except Exception as exc:  # the preview is a view: the recording goes on without it
            self.broken = True
            self.take.say(f"live preview failed ({type(exc).__name__}: {exc}); recording on without it")
            return False
        return True
