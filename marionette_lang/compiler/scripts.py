"""Scripts: keys, `interpolate`, eases and tracks resolved for a body into a `Clip`.

A script's key i falls at the sum of the earlier keys' inbetween counts plus one each
(`then N` puts N generated frames between two keys). Keys are checked against limits
where their poses meet a body (compiler.poses); the frames generated between them are
checked where a scene plays the script, on exactly the frames the runtime samples
(`check_frames`), because a spline can overshoot limits that every key respects.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from lark import Token, Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import Decl, Table
from marionette_lang.compiler.poses import AXIS_LETTERS, REST, Entry, Poses, deg
from marionette_lang.compiler.syntax import child, span, subtrees, tokens
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import AXES, EASES, INTERPOLATIONS, Body, Clip, Figure, Layer, PoseValues, Track
from marionette_lang.core.names import did_you_mean
from marionette_lang.runtime.curves import LIMIT_TOLERANCE, hold_limits
from marionette_lang.runtime.inbetween import fixed_axes, sample_clip
from marionette_lang.runtime.layers import active_from, covers, driven

DEFAULT_FPS = 30.0
CHUNK = 8192  # scene frames sampled at once by `check_frames`: bounded memory for long scenes
ONCE = "keep one: the file should say what it means once"


class Scripts:
    def __init__(self, table: Table, bodies: Bodies, poses: Poses, diags: Diagnostics, clamp: bool,
                 count: Callable[[str, Token], int | None], fps: Callable[[str, Tree], float | None]):
        self.table, self.bodies, self.poses, self.diags, self.clamp = table, bodies, poses, diags, clamp
        self._count, self._fps = count, fps
        self._reported: set[tuple[object, ...]] = set()  # each script's segment axis is reported once

    def target(self, decl: Decl) -> str | None:
        tok = tokens(next(t for t in subtrees(decl.tree) if t.data == "target"))[0]
        if str(tok) not in self.table.body:
            self.diags.error("E030", f"unknown class `{tok}` for script `{decl.name}`", span(decl.path, tok),
                             did_you_mean(str(tok), self.table.classes))
            return None
        return str(tok)

    def check_script(self, decl: Decl) -> None:
        """Check a script on its own class, so a script no figure plays is checked too."""
        target = self.target(decl)
        body = self.bodies.get(target) if target is not None else None
        if body is not None:
            self.clip(decl, body, 0, DEFAULT_FPS, decl.span)

    def clip(self, script: Decl, body: Body, start: int, scene_fps: float, where: Span) -> Clip | None:
        path = script.path
        target = str(tokens(next(t for t in subtrees(script.tree) if t.data == "target"))[0])
        fps = None
        interpolate: Tree | None = None
        frames: list[int] = []
        keys: list[PoseValues] = []
        eases: list[str] = []
        key_items = [t for t in subtrees(script.tree) if t.data == "key"]
        ok = True
        frame = 0
        for item in subtrees(script.tree):
            if item.data == "fps":
                fps = self._fps(path, item)
            elif item.data == "interpolate" and interpolate is not None:
                self.diags.error("E031", f"`interpolate` is set twice in `{script.name}` (first on line "
                                 f"{span(path, interpolate).line})", span(path, item), ONCE)
                ok = False
            elif item.data == "interpolate":
                interpolate = item
        mode = self._name(path, interpolate, "interpolation", INTERPOLATIONS) if interpolate else "linear"
        if not key_items:
            self.diags.error("E054", f"script `{script.name}` has no keys", script.span,
                             "add `key POSE then N` lines")
            return None
        for n, item in enumerate(key_items):
            pose_tok = item.children[0]
            values = self._key_pose(path, pose_tok, str(pose_tok), target, script.name, body)
            ease = self._ease(path, child(item, "ease"))
            if values is None or ease is None:
                ok = False
            else:
                keys.append(values)
                eases.append(ease)
            frames.append(frame)
            then_tok = next((c for c in item.children[1:] if isinstance(c, Token)), None)
            if then_tok is not None:
                then = self._count(path, then_tok)
                if then is None:
                    ok = False
                elif then < 0:
                    self.diags.error("E023", "an inbetween count cannot be negative", span(path, then_tok))
                    ok = False
                elif n == len(key_items) - 1:
                    self.diags.warning("W001", f"`then {then}` on the last key of `{script.name}` has no next key",
                                       span(path, then_tok), "the script ends at its last key")
                else:
                    frame += then + 1
            elif n < len(key_items) - 1:
                frame += 1
        tracks = self._tracks(path, [t for t in subtrees(script.tree) if t.data == "track"], body, script.name)
        if not ok or mode is None or tracks is None:
            return None
        rate = (fps if fps is not None else scene_fps) / scene_fps
        drives = {t.segment for t in tracks}.union(*(self.poses.named(str(k.children[0]), body) for k in key_items))
        return Clip(script.name, start, rate, tuple(frames), tuple(keys), where, mode,
                    tuple(eases) if any(e != "linear" for e in eases) else (), tracks, Layer(tuple(sorted(drives))))

    def _key_pose(self, path: str, tok: Token, pose: str, target: str, script: str, body: Body) -> PoseValues | None:
        if pose != REST:
            if pose not in self.table.pose:
                self.diags.error("E030", f"unknown pose `{pose}`", span(path, tok),
                                 did_you_mean(pose, self.poses.known()))
                return None
            decl = self.poses.decl(pose)
            if decl is None:
                return None
            if decl.target not in self.bodies.lineage(target):
                self.diags.error("E042", f"pose {pose} is for {decl.target}; script {script} is for {target}",
                                 span(path, tok), f"use a pose declared `for {target}` or for a class it extends")
                return None
        return self.poses.values(pose, body)

    def _name(self, path: str, item: Tree, what: str, known: tuple[str, ...]) -> str | None:
        """An interpolation's or ease's name, checked (E045 with a did-you-mean)."""
        tok = item.children[0]
        if str(tok) in known:
            return str(tok)
        self.diags.error("E045", f"unknown {what} `{tok}`", span(path, tok),
                         did_you_mean(str(tok), known) or f"{what}s: {', '.join(known)}")
        return None

    def _ease(self, path: str, item: Tree | None) -> str | None:
        return "linear" if item is None else self._name(path, item, "ease", EASES)

    # -- tracks -------------------------------------------------------------------------------
    def _tracks(self, path: str, items: list[Tree], body: Body, script: str) -> tuple[Track, ...] | None:
        """One Track per segment axis a `track` block names; None after reporting a problem."""
        out: list[Track] = []
        ok = True
        seen: dict[str, Tree] = {}
        for item in items:
            seg_tok = item.children[0]
            name = str(seg_tok)
            if name in seen:
                self.diags.error("E031", f"`track {name}` is set twice in `{script}` (first on line "
                                 f"{span(path, seen[name]).line})", span(path, seg_tok), ONCE)
                ok = False
                continue
            seen[name] = item
            if name not in body.names:
                self.diags.error("E030", f"unknown segment `{name}` in a track of script `{script}`",
                                 span(path, seg_tok), did_you_mean(name, body.names))
                ok = False
                continue
            timelines = self._points(path, item, body, body.index(name))
            if timelines is None:
                ok = False
                continue
            for axis, points in sorted(timelines.items()):
                frames, values, eases = zip(*points, strict=True)
                out.append(Track(body.index(name), axis, frames, values, eases, span(path, seg_tok)))
        return tuple(out) if ok else None

    def _points(self, path: str, item: Tree, body: Body, seg: int) -> dict[int, list[tuple[float, float, str]]] | None:
        """Each named axis's (frame, value, ease) points; frames must increase from point to point."""
        timelines: dict[int, list[tuple[float, float, str]]] = {}
        ok = True
        last: tuple[int, int] | None = None  # the previous point's frame and line
        for point in subtrees(item):
            frame_tok = point.children[0]
            frame = self._count(path, frame_tok)
            ease = self._ease(path, child(point, "ease"))
            if frame is not None and frame < 0:
                self.diags.error("E023", "a track frame cannot be negative", span(path, frame_tok))
                frame = None
            if frame is not None and last is not None and frame <= last[0]:
                self.diags.error("E046", f"track point at frame {frame} does not come after the one at frame "
                                 f"{last[0]} (line {last[1]})", span(path, frame_tok),
                                 "write a track's points in increasing frame order, one point per frame")
                frame = None
            if frame is None or ease is None:
                ok = False
                continue
            last = (frame, frame_tok.line or 0)
            named: set[int] = set()
            for k, part in enumerate(point.children):
                if not (isinstance(part, Tree) and part.data == "axis_value"):
                    continue
                axis = AXIS_LETTERS.index(str(part.children[0]))
                value = units.token_quantity(path, part.children[1], units.ANGLE, self.diags)
                if axis in named:
                    self.diags.error("E031", f"`{AXES[axis]}` is set twice at frame {frame} of track "
                                     f"`{item.children[0]}`", span(path, part), ONCE)
                    value = None
                named.add(axis)
                if value is None:
                    ok = False
                    continue
                limit = body.segments[seg].limits[axis]
                if limit is not None and not limit[0] - LIMIT_TOLERANCE <= value <= limit[1] + LIMIT_TOLERANCE:
                    # A track point is a key for one axis: checked (or clamped) as a pose's angle is.
                    ok = ok and self.clamp
                    entry = Entry(str(item.children[0]), path, point, (axis, value, k), None)
                    value = self.poses.check_angle(body, seg, axis, value, entry, k)
                timelines.setdefault(axis, []).append((float(frame), value, ease))
        return timelines if ok else None

    # -- limits on every generated frame ----------------------------------------------------------
    def check_frames(self, scene: str, figure: Figure, first: int, last: int) -> None:
        """Limits and locks on every scene frame (first..last) a play of a script covers: E047 and
        E048, or with --clamp the warnings W047 and W048 (the runtime's `hold_limits` clamps the
        same frames). Frames a play holds before its start or after its end are represented by one."""
        clips = figure.clips
        starts, hidden = active_from(clips), covers(figure)  # where later layers hide each (runtime.layers)
        for n, clip in enumerate(clips):
            if not isinstance(clip, Clip) or hold_limits(np.array([k.angles for k in clip.keys]), figure.body)[1].any():
                continue  # a key outside its limit has been reported (E040): its curve would only repeat that
            shown = driven(clip.layer, len(figure.body.segments))
            until = hidden[n][shown].max(initial=-np.inf)  # the first frame no segment of it shows
            if until == -np.inf:
                continue  # it drives nothing (W161): its frames are the rest pose
            lo = first if starts[n] == -np.inf else max(first, clip.start)
            hi = last if until == np.inf else min(last, int(until) - 1)
            lo, hi = max(lo, clip.start - 1), min(hi, clip.start + math.ceil(clip.length / clip.rate) + 1)
            found: dict[tuple[int, int], list[float]] = {}  # (segment, axis or -1 for its lock) -> first hit
            for a in range(lo, hi + 1, CHUNK):
                frames = np.arange(a, min(hi, a + CHUNK - 1) + 1, dtype=np.float64)
                t = (frames - clip.start) * clip.rate
                angles = sample_clip(clip, t, fixed_axes(figure.body))[0]
                _, outside, broken = hold_limits(angles, figure.body)
                seen = frames[:, None] < np.where(shown, hidden[n], -np.inf)[None]  # (F, S): what shows
                outside &= seen[:, :, None]
                broken &= seen
                hits = [(s, ax, outside[:, s, ax]) for s, ax in zip(*np.nonzero(outside.any(axis=0)), strict=True)]
                hits += [(s, -1, broken[:, s]) for s in np.nonzero(broken.any(axis=0))[0]]
                for s, ax, rows in hits:
                    r = int(np.argmax(rows))
                    record = found.setdefault((int(s), int(ax)), [frames[r], t[r], *angles[r, s], 0])
                    record[-1] += int(rows.sum())
            for (s, ax), record in found.items():
                self._report(scene, figure.body, clip, s, ax, record)

    def _report(self, scene: str, body: Body, clip: Clip, s: int, ax: int, record: list[float]) -> None:
        frame, t, *values, count = record
        seg = body.segments[s]
        key = (clip.script, seg.name, ax, seg.limits[ax] if ax >= 0 else seg.lock)
        if key in self._reported:
            return
        self._reported.add(key)
        frames = f"{int(count)} frame" + ("s" if count != 1 else "")
        if ax >= 0:
            limit = seg.limits[ax]
            assert limit is not None
            message = (f"script `{clip.script}` takes `{seg.name}` {AXES[ax]} to {deg(values[ax])} at frame "
                       f"{int(frame)} of scene `{scene}`, outside its limit {deg(limit[0])}..{deg(limit[1])}")
            code, where, clamped = "47", self._where(clip, s, ax, t), f"; clamped on {frames}"
            hint = ("pass `--clamp` to clamp generated frames with a warning, write `interpolate bspline` "
                    "(it stays within its keys), or add a key where the curve overshoots")
            if clip.interpolate == "slerp":
                hint = ("slerp's shortest arc can leave a joint that does not turn about every axis: pass "
                        "`--clamp` to clamp generated frames with a warning, or interpolate per angle "
                        "(`interpolate linear`, `spline` or `bspline`)")
        else:
            lock = seg.lock
            assert lock is not None
            a, c = AXES[lock.axis], AXES[lock.cond_axis]
            message = (f"script `{clip.script}` breaks the lock of `{seg.name}` at frame {int(frame)} of scene "
                       f"`{scene}`: {a} is {deg(values[lock.axis])} while {c} is {deg(values[lock.cond_axis])}, "
                       f"and {a} is held at 0deg unless {c} > {deg(lock.threshold)}")
            code, where, clamped = "48", self._where(clip, s, lock.axis, t), f"; {a} set to 0deg on {frames}"
            hint = (f"pass `--clamp` to set {a} to 0deg on such frames with a warning, or add a key that "
                    f"bends {c} past {deg(lock.threshold)} before {a} moves")
        if self.clamp:
            self.diags.warning("W0" + code, message + clamped, where)
        else:
            self.diags.error("E0" + code, message, where, hint)

    def _where(self, clip: Clip, s: int, axis: int, t: float) -> Span:
        """The key, or track point, that starts the interval holding script time t."""
        decl = self.table.script[clip.script]
        track = next((tr for tr in clip.tracks if tr.segment == s and tr.axis == axis), None)
        if track is None:
            keys = [k for k in subtrees(decl.tree) if k.data == "key"]
            return span(decl.path, keys[max(0, int(np.searchsorted(clip.key_frames, t, side="right")) - 1)])
        block = next(b for b in subtrees(decl.tree) if b.data == "track" and span(decl.path, b.children[0])
                     == track.span)
        points = [p for p in subtrees(block) if any(isinstance(v, Tree) and v.data == "axis_value"
                                                    and str(v.children[0]) == AXES[axis] for v in p.children)]
        return span(decl.path, points[max(0, int(np.searchsorted(track.frames, t, side="right")) - 1)])
