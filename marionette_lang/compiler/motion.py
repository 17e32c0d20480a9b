"""Motion sources besides scripts: `take "FILE"` and `walk { ... }` in a figure.

Both become `Samples`: angles at consecutive frames of the source's own rate, checked
against the figure's class here, so the runtime only interpolates. A take is typed by
class like a script; gaps in it (NaN samples) are filled by interpolating in time and
reported, never silently. A walk is the thesis's synthetic walker mapped onto the body
and solved to angles.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np
from lark import Token, Tree

from marionette_lang.compiler.samples import SampleChecks
from marionette_lang.compiler.syntax import span
from marionette_lang.core.diagnostics import Span
from marionette_lang.core.ir import Body, Layer, Samples
from marionette_lang.core.names import did_you_mean
from marionette_lang.core.take import Take, TakeError, load_take


class MotionSources(SampleChecks):
    """Takes and walks to `Samples`, with the checks they share with tracked takes (compiler.samples)."""

    # -- takes ---------------------------------------------------------------------------
    def take(self, path: str, part: Tree, figure: str, body: Body, fps: float) -> Samples | None:
        tok = part.children[0]
        assert isinstance(tok, Token)
        where = span(path, tok)
        label = str(tok)[1:-1]
        start, offset = self.start_frame(path, part), self.offset_frames(path, part)
        file = Path(path).parent / label
        try:
            take = load_take(file)
        except TakeError as exc:
            self.diags.error("E090", str(exc), where, "takes are written by `marionette import bvh` and `import c3d`; "
                             "the path is relative to this file")
            return None
        if start is None or offset is None or not self._typed(take, label, figure, body, where):
            return None
        skip = self.skip(path, part, offset, f"take `{label}`", take.frame_count, take.fps, fps)
        if skip is None:
            return None
        if take.kind == "points":
            return self._point_take(take, label, start, skip, body, fps, where)
        assert take.angles is not None and take.root_at is not None
        index = {name: i for i, name in enumerate(body.names)}
        unknown = [n for n in take.names if n not in index]
        if unknown:
            self.diags.error("E092", f"take `{label}` has angles for `{unknown[0]}`, which {body.name} does not have"
                             + (f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""), where,
                             did_you_mean(unknown[0], body.names) or "re-import the take for this class")
            return None
        filled = self.filled(take.angles, label, take.names, where)[skip:]
        rest = np.array([s.rest for s in body.segments])
        angles = np.broadcast_to(rest, (len(filled), *rest.shape)).copy()
        angles[:, [index[n] for n in take.names]] = filled
        root_at = self.filled(take.root_at[:, None], label, ("root translation",), where)[skip:, 0]
        held = self.within_limits(angles, body, f"take `{label}`", where, start, take.fps / fps)
        if held is None:
            return None
        drives = Layer(tuple(sorted(index[n] for n in take.names)))  # the segments it carries
        return Samples("take", label, start, take.fps / fps, held, root_at, span(path, part), drives)

    def _typed(self, take: Take, label: str, figure: str, body: Body, where: Span) -> bool:
        """A take is for a class, like a script: usable by that class and the classes extending it."""
        if not take.class_name:
            self.diags.error("E091", f"take `{label}` holds {take.kind} with no class, so no figure can play it "
                             "directly", where, "marker takes are bound to a figure through a tracker")
            return False
        if take.class_name not in body.lineage:
            self.diags.error("E042", f"take {label} is for {take.class_name}; figure {figure} is a {body.class_name}",
                             where, f"play a take recorded for {body.class_name}"
                             + (f" or for one of {', '.join(body.lineage[1:])}" if len(body.lineage) > 1 else ""))
            return False
        return True

    def _point_take(self, take: Take, label: str, start: int, skip: int, body: Body, fps: float,
                    where: Span) -> Samples | None:
        """Joint points named after the segments whose distal end they are: solved to angles."""
        from marionette_lang.runtime.solve import solve

        assert take.points is not None
        index = {name: i for i, name in enumerate(body.names)}
        unknown = [n for n in take.names if n not in index]
        if unknown:
            self.diags.error("E092", f"take `{label}` has a point `{unknown[0]}` that is not a segment of "
                             f"{body.name}", where, "a point take played directly names each point after the "
                             "segment whose distal joint it is")
            return None
        points = np.full((take.frame_count, len(body.segments), 3), np.nan)
        points[:, [index[n] for n in take.names]] = self.filled(take.points, label, take.names, where, np.nan)
        solution = solve(body, points[skip:])
        self.length_warnings(solution.warnings, f"take `{label}`", where)
        held = self.within_limits(solution.angles, body, f"take `{label}`", where, start, take.fps / fps)
        if held is None:
            return None
        drives = Layer(tuple(sorted({0, *(index[n] for n in take.names)})))  # its points' segments and the root
        return Samples("take", label, start, take.fps / fps, held, solution.root_at, where, drives)

    # -- walks ---------------------------------------------------------------------------
    def walk(self, path: str, part: Tree, figure: str, body: Body, fps: float) -> Samples | None:
        from marionette_lang.compiler.walk_options import read_walk

        return read_walk(self, path, part, figure, body, fps, self._walks)

    @cached_property
    def _walks(self) -> dict[object, object]:
        """Walks solved in this compile, by their options, rate and body: the same walk written
        many times (a careless or hostile file) is simulated and solved once."""
        return {}
