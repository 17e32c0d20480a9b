"""What `plot` is asked to draw, checked against the scene: the figure and the segments (E076)."""

from __future__ import annotations

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Scene
from marionette_lang.core.names import did_you_mean


def choose_figure(scene: Scene, name: str | None, diags: Diagnostics) -> Figure | None:
    """The figure named, or the scene's only one; None with E076 in `diags`."""
    names = [f.name for f in scene.figures]
    if name is None:
        if len(scene.figures) == 1:
            return scene.figures[0]
        diags.error("E076", f"scene {scene.name} has {len(names) or 'no'} figure{'s' * (len(names) != 1)}; "
                    "say which with --figure", None,
                    f"figures: {', '.join(names)}" if names else "add a figure to the scene")
        return None
    figure = next((f for f in scene.figures if f.name == name), None)
    if figure is None:
        diags.error("E076", f"scene {scene.name} has no figure `{name}`", None,
                    did_you_mean(name, names) or (f"figures: {', '.join(names)}" if names else
                                                  "the scene has no figures"))
    return figure


def choose_segments(figure: Figure, names: list[str], diags: Diagnostics) -> tuple[str, ...] | None:
    """The segments asked for, in that order, each once; None with E076 for each unknown one."""
    known = [s.name for s in figure.body.segments]
    ok = True
    for name in names:
        if name not in known:
            diags.error("E076", f"figure {figure.name} ({figure.body.name}) has no segment `{name}`", None,
                        did_you_mean(name, known) or f"segments: {', '.join(known[:12])}"
                        + (", ..." if len(known) > 12 else ""))
            ok = False
    return tuple(dict.fromkeys(names)) if ok else None
