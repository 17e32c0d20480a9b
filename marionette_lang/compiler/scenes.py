"""Scenes: figures with their plays, walks and takes, and cameras.

A `play` starts a script (compiler.scripts resolves it into a clip) at a scene frame;
script frames map to scene frames by the ratio of rates. A figure's sources are layers, ordered
by start (compiler.layers reads their options and checks what the layering hides).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from functools import partial

from lark import Token, Tree

from marionette_lang.compiler import budget, units
from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import Decl, Table
from marionette_lang.compiler.layers import check_layers, check_limits, with_layer
from marionette_lang.compiler.lights import read_lights
from marionette_lang.compiler.motion import MotionSources
from marionette_lang.compiler.poses import Poses
from marionette_lang.compiler.scripts import DEFAULT_FPS, Scripts
from marionette_lang.compiler.styles import StyleReader
from marionette_lang.compiler.syntax import span, subtrees, tokens
from marionette_lang.compiler.tracked_take import TrackedTakes
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import Body, Camera, Clip, Figure, Motion, RecordingProcessor, Scene, Styles
from marionette_lang.core.names import did_you_mean

MIN_FPS, MAX_FPS = 0.001, 100_000.0
FRAME_ALL_DIRECTION = (0.85, 0.45, 0.3)  # `frame all` alone: the automatic view's direction, from the motion
MAX_FRAME = 10**12  # frame numbers beyond this are surely typos, and would lose float precision


def _count(diags: Diagnostics, path: str, tok: Token) -> int | None:
    value = units.token_quantity(path, tok, units.COUNT, diags)
    if value is None:
        return None
    if abs(value) > MAX_FRAME:
        diags.error("E051", f"frame number `{tok}` is out of range", span(path, tok),
                    f"frames lie within +/-{MAX_FRAME:.0e}")
        return None
    return int(value)


def _fps(diags: Diagnostics, path: str, item: Tree) -> float | None:
    """`fps 30` as in SPEC section 3: a bare number is frames per second; `30fps`, `30Hz` too."""
    tok = item.children[0]
    bare = not units.split(str(tok))[1]
    value = units.token_quantity(path, tok, units.FACTOR if bare else units.RATE, diags)
    if value is not None and not MIN_FPS <= value <= MAX_FPS:  # so rates' ratios stay finite
        diags.error("E053", f"a frame rate must lie between {MIN_FPS:g}fps and {MAX_FPS:g}fps",
                    span(path, item))
        return None
    return value


class Scenes:
    def __init__(self, table: Table, bodies: Bodies, poses: Poses, diags: Diagnostics,
                 max_points: int | None = None, clamp: bool = False,
                 recordings: Mapping[str, RecordingProcessor] | None = None, *, memory_budget: int | None = None):
        self.table, self.bodies, self.poses, self.diags = table, bodies, poses, diags
        self.budget = memory_budget if memory_budget is not None else budget.memory_budget_from_env()
        self.styles = StyleReader(diags, max_points)
        self.motion = MotionSources(diags, clamp)
        # `.mtake` via a tracker, through the processor the command layer gave; `.npz` to motion
        self.takes = TrackedTakes(table, bodies, self.motion, diags, recordings or {})
        # Partials over `diags`, not bound methods handed to `Scripts`: those would make a reference
        # cycle through this object, and every tree it holds would wait for the cyclic collector.
        self._count, self._fps = partial(_count, diags), partial(_fps, diags)
        self.scripts = Scripts(table, bodies, poses, diags, clamp, self._count, self._fps)

    def _num(self, path: str, tok: Token, kind: str) -> float | None:
        return units.token_quantity(path, tok, kind, self.diags)

    # -- scripts (compiler.scripts) ------------------------------------------------------
    def check_script(self, decl: Decl) -> None:
        self.scripts.check_script(decl)

    def script_fps(self, decl: Decl) -> float | None:
        """A script's own `fps`, read as its clips read it; None when it has none (it plays at the
        scene's rate). For tools that show the rate apart from the clip (diff), which holds only a ratio."""
        item = next((c for c in subtrees(decl.tree) if c.data == "fps"), None)
        return self._fps(decl.path, item) if item is not None else None

    # -- scenes ---------------------------------------------------------------------------
    def scene(self, decl: Decl) -> Scene | None:
        path, tree = decl.path, decl.tree
        self.takes.performers.scene()
        fps = DEFAULT_FPS
        frames: tuple[int, int] | None = None
        figures: list[Figure] = []
        cameras: list[Camera] = []
        seen: dict[str, Span] = {}
        ok = True
        for item in subtrees(tree):
            if item.data == "fps":
                fps = self._fps(path, item) or fps
            elif item.data == "frames":
                a, b = (self._count(path, t) for t in item.children)
                if a is None or b is None:
                    ok = False
                elif b < a:
                    self.diags.error("E051", f"frames {a}..{b} end before they start", span(path, item),
                                     f"write `frames {b}..{a}`")
                    ok = False
                else:
                    frames = (a, b)
        styles = self.styles.read(path, [t for t in subtrees(tree) if t.data == "style"], Styles())
        styles = replace(styles, light=read_lights(self.diags, path, [t for t in subtrees(tree) if t.data == "light"],
                                                   styles.light))
        figure_names = [str(t.children[0]) for t in subtrees(tree) if t.data == "figure"]
        for item in subtrees(tree):
            if item.data not in ("figure", "camera"):
                continue
            name = str(item.children[0])
            where = span(path, item.children[0])
            if name in seen:
                self.diags.error("E031", f"`{name}` is already a figure or camera of scene `{decl.name}` "
                                 f"(line {seen[name].line})", where, "figures and cameras share the scene's names")
                ok = False
                continue
            seen[name] = where
            if item.data == "figure":
                fig = self._figure(decl, item, fps, styles)
                ok = ok and fig is not None
                if fig is not None:
                    figures.append(fig)
            else:
                cam = self._camera(path, item, figure_names)
                ok = ok and cam is not None
                if cam is not None:
                    cameras.append(cam)
        if not ok:
            return None
        frames_item = next((t for t in subtrees(tree) if t.data == "frames"), None)
        if frames is None:
            last = max((c for f in figures for c in f.clips), key=budget.motion_end, default=None)
            if last is not None and not budget.motion_end(last) <= MAX_FRAME:  # a very slow script runs past any frame
                self.diags.error("E051", f"{last.name} ends after frame {MAX_FRAME:.0e}", last.span,
                                 "give the scene `frames A..B`, or check the script's fps")
                return None
            frames = budget.frame_span(None, [last] if last is not None else [])
            where = decl.span if last is None else last.span  # the play that sets the scene's length
        else:
            where = decl.span if frames_item is None else span(path, frames_item)
        if not self._fits(decl, frames, figures, where, frames_item is not None):
            return None  # refused from the declared sizes, before a frame is sampled
        for figure in figures:
            self.scripts.check_frames(decl.name, figure, frames[0], frames[1])
            check_layers(self.diags, decl.name, figure, frames[0], frames[1])
            check_limits(self.diags, self.motion.clamp, decl.name, figure, frames[0], frames[1])
        return Scene(decl.name, fps, frames[0], frames[1], tuple(figures), tuple(cameras), decl.span)

    def _fits(self, decl: Decl, frames: tuple[int, int], figures: list[Figure], where: Span, declared: bool) -> bool:
        """The scene's budgets (compiler.budget), checked before any frame is sampled: the runtime's
        frames x joints, the joint paths and the clouds against the memory budget (E052), the
        clouds' points over all figures against the points cap (E071). `where` is what sets the frames."""
        name = decl.name
        count = budget.frame_count(frames)
        bodies = [f.body for f in figures]
        need = budget.runtime_bytes(count, bodies)
        hint = "raise the budget with --memory-budget BYTES (or MARIONETTE_MEMORY_BUDGET)"
        if need > self.budget:
            joints = sum(budget.joint_count(b) for b in bodies)
            self.diags.error("E052", f"scene `{name}` needs about {budget.size(need)} ({count} frames x {joints} "
                             f"joints), over the memory budget of {budget.size(self.budget)}", where,
                             ("shorten `frames`, or " if declared else "give the scene `frames A..B`, shorten the "
                              "play (its `then` counts, track frames or the script's `fps`), or ") + hint)
            return False
        paths = budget.path_bytes(bodies)
        if need + paths > self.budget:
            deepest = max(figures, key=lambda f: budget.path_chars(f.body))
            self.diags.error("E052", f"scene `{name}` needs about {budget.size(need + paths)} with its USD joint "
                             f"paths ({budget.path_chars(deepest.body):,} characters for figure `{deepest.name}` "
                             f"alone), over the memory budget of {budget.size(self.budget)}", deepest.span,
                             "every joint's path names all its ancestors: flatten the deepest chain of parents, "
                             "or " + hint)
            return False
        points = budget.cloud_points(f.styles.cloud.points for f in figures)
        cap = self.styles.max_points
        if points > cap and not self.styles.over_cap:
            self.diags.error("E071", f"scene `{name}` has {points:,} cloud points over its {len(figures)} figures, "
                             f"over the cap of {cap:,} points a scene", decl.span,
                             "every figure's cloud is sampled and written, drawn or not: lower `points` in "
                             "`style cloud`, or raise the cap with --max-points N (or MARIONETTE_MAX_POINTS)")
            return False
        clouds = budget.cloud_bytes(points)
        if need + paths + clouds > self.budget and not self.styles.over_cap:
            plural = "s" * (len(figures) != 1)
            self.diags.error("E052", f"scene `{name}` needs about {budget.size(need + paths + clouds)} with its "
                             f"{points:,} cloud points over {len(figures)} figure{plural}, over the memory budget "
                             f"of {budget.size(self.budget)}", decl.span,
                             "lower `points` in `style cloud`, shorten `frames`, or " + hint)
            return False
        return True

    def _figure(self, scene: Decl, item: Tree, fps: float, styles: Styles) -> Figure | None:
        path = scene.path
        name = str(item.children[0])
        base_tok = tokens(next(t for t in subtrees(item) if t.data == "base"))[0]
        base = str(base_tok)
        if base not in self.table.body:
            self.diags.error("E030", f"unknown class or species `{base}`", span(path, base_tok),
                             did_you_mean(base, self.table.body))
            return None
        body = self.bodies.get(base)
        if body is None:
            return None
        at = (0.0, 0.0, 0.0)
        facing = 0.0
        clips: list[Motion] = []
        ok = True
        for part in subtrees(item):
            if part.data == "at":
                vec = [self._num(path, t, units.LENGTH) for t in part.children]
                if vec[0] is None or vec[1] is None or vec[2] is None:
                    ok = False
                else:
                    at = (vec[0], vec[1], vec[2])
            elif part.data == "facing":
                value = self._num(path, part.children[0], units.ANGLE)
                ok = ok and value is not None
                facing = value if value is not None else 0.0
            elif part.data in ("play", "walk", "take"):
                if part.data == "take":  # a recording performed in context plays where it was: its scene's name
                    source = self.takes.take(path, part, name, body, fps, scene=scene.name)
                else:
                    source = (self._play if part.data == "play" else self.motion.walk)(path, part, name, body, fps)
                layered = None if source is None else with_layer(self.diags, path, part, source)
                ok = ok and layered is not None
                if layered is not None:
                    clips.append(layered)
        if not ok:
            return None
        clips.sort(key=lambda c: c.start)
        own = self.styles.read(path, [t for t in subtrees(item) if t.data == "style"], styles)
        own = replace(own, light=read_lights(self.diags, path, [t for t in subtrees(item) if t.data == "light"],
                                             own.light))
        return Figure(name, body, at, facing, tuple(clips), span(path, item.children[0]), own)

    def _play(self, path: str, part: Tree, figure: str, body: Body, fps: float) -> Clip | None:
        script_tok, start_tok = part.children[:2]
        script = str(script_tok)
        decl = self.table.script.get(script)
        if decl is None:
            self.diags.error("E030", f"unknown script `{script}`", span(path, script_tok),
                             did_you_mean(script, self.table.script))
            return None
        target = self.scripts.target(decl)
        if target is None:
            return None
        if target not in body.lineage:
            self.diags.error("E042", f"script {script} is for {target}; figure {figure} is a {body.class_name}",
                             span(path, script_tok), f"play a script declared `for {body.class_name}`"
                             + (f" or for one of {', '.join(body.lineage[1:])}" if len(body.lineage) > 1 else ""))
            return None
        start = self._count(path, start_tok)
        if start is None:
            return None
        return self.scripts.clip(decl, body, start, fps, span(path, part))

    def _camera(self, path: str, item: Tree, figures: list[str]) -> Camera | None:
        """A camera; `figures` are the scene's figure names, which `around`, `look at` and `follow` may name."""
        name = str(item.children[0])
        spec = next((t for t in subtrees(item) if t.data in ("globe", "look_from")), None)
        fit = next((t for t in subtrees(item) if t.data == "frame_all"), None)
        follows = [t for t in subtrees(item) if t.data == "follow"]
        if spec is None and fit is None:
            self.diags.error("E055", f"camera `{name}` has no placement", span(path, item),
                             "write `globe lon 30deg lat 15deg radius 4m`, `from X Y Z look at X Y Z` or `frame all`")
            return None
        origin = aim = None
        if spec is None:
            eye, target = FRAME_ALL_DIRECTION, (0.0, 0.0, 0.0)
        elif spec.data == "look_from":
            numbers = [t for t in spec.children if isinstance(t, Token)]
            vec = [self._num(path, t, units.LENGTH) for t in numbers]
            if any(v is None for v in vec):
                return None
            eye = tuple(vec[:3])
            target = tuple(vec[3:]) if len(vec) == 6 else (0.0, 0.0, 0.0)
            if len(vec) == 3:  # `look at FIGURE`
                aim = self._subject(path, spec, name, figures)
                if aim is None:
                    return None
        else:
            parts: dict[str, float] = {}
            for part in subtrees(spec):
                if part.data == "subject":
                    continue
                key, tok = part.children
                kind = units.LENGTH if str(key) == "radius" else units.ANGLE
                value = self._num(path, tok, kind)
                if value is None:
                    return None
                parts[str(key)] = value
            if "radius" not in parts or parts["radius"] <= 0:
                self.diags.error("E055", f"camera `{name}` needs a positive globe radius", span(path, spec),
                                 "for example `globe lon 30deg lat 15deg radius 4m`")
                return None
            lon, lat, r = parts.get("lon", 0.0), parts.get("lat", 0.0), parts["radius"]
            eye = (r * math.cos(lat) * math.cos(lon), r * math.cos(lat) * math.sin(lon), r * math.sin(lat))
            target = (0.0, 0.0, 0.0)
            if any(t.data == "subject" for t in subtrees(spec)):
                origin = aim = self._subject(path, spec, name, figures)
                if aim is None:
                    return None
        if spec is not None and aim is None and math.dist(eye, target) < 1e-9:  # type: ignore[arg-type]
            self.diags.error("E055", f"camera `{name}` looks at its own position", span(path, spec))
            return None
        follow = None
        if follows:
            if len(follows) > 1:
                self.diags.error("E055", f"camera `{name}` follows more than one figure", span(path, follows[1]),
                                 "keep one `follow`")
                return None
            follow = self._subject(path, follows[0], name, figures)
            if follow is None:
                return None
        if fit is not None and (aim is not None or follow is not None):
            self.diags.error("E055", f"camera `{name}` cannot both `frame all` and aim at or follow a figure",
                             span(path, fit), "`frame all` fits the whole motion from a fixed place: drop it, "
                             "or drop `around`, `look at FIGURE` and `follow`")
            return None
        extra = {"origin": origin, "aim": aim, "follow": follow, "frame_all": fit is not None}
        box = next((t for t in subtrees(item) if t.data == "viewbox"), None)
        if box is None:
            return Camera(name, eye, target, span(path, item.children[0]), **extra)  # type: ignore[arg-type]
        near, far, size = (self._num(path, t, units.LENGTH) for t in box.children)
        if near is None or far is None or size is None:
            return None
        if not 0 < near < far or size <= 0:
            self.diags.error("E055", f"viewbox of camera `{name}` needs 0 < near < far and a positive size",
                             span(path, box), "the thesis's usual viewbox is `viewbox 1m 100m 2m`")
            return None
        return Camera(name, eye, target, span(path, item.children[0]), near, far, size,  # type: ignore[arg-type]
                      **extra)

    def _subject(self, path: str, part: Tree, camera: str, figures: list[str]) -> str | None:
        """The figure a camera's `around`, `look at` or `follow` names (E056 when the scene has none such)."""
        node = next((t for t in subtrees(part) if t.data == "subject"), part)
        tok = tokens(node)[0]
        name = str(tok)
        if name not in figures:
            self.diags.error("E056", f"camera `{camera}` names `{name}`, which is no figure of this scene",
                             span(path, tok), did_you_mean(name, figures) or
                             (f"figures: {', '.join(figures)}" if figures else "the scene has no figures"))
            return None
        return name
