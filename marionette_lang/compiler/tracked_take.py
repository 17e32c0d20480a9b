"""`take "FILE.mtake" via TRACKER [offset N] [from M]`: a suit recording played on a figure (issue 5);
`take "trial.c3d" via TRACKER` (or `.trc`): a lab's markers through the tracker's marker set (issue 14).

Every `take` of a figure comes here; `.npz` takes go on to `MotionSources.take` unchanged. A
`.mtake` is raw LED samples, so it needs the tracker that was worn: its class types the take as a
script's does, and the recording's processor turns the samples into angles at the take's own rate,
within the body's limits. The processors are given by the command layer (for `.mtake`, tracking's
pipeline: triangulate, fill gaps, filter, solve), so the compiler does not import them. The result
is `Samples` like any take, so the runtime resamples it to the scene's frames.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from lark import Token, Tree

from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import Table
from marionette_lang.compiler.motion import MotionSources
from marionette_lang.compiler.performers import Performers
from marionette_lang.compiler.syntax import child, span
from marionette_lang.compiler.trackers import Trackers
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import Body, Layer, RecordedAt, RecordingError, RecordingProcessor, Samples, Tracker
from marionette_lang.core.names import did_you_mean

RECORDING = ".mtake"  # what `marionette record` writes
MARKER_FILES = (".c3d", ".trc")  # a lab's markers: solved through a tracker's marker set (issue 14)


class TrackedTakes:
    def __init__(self, table: Table, bodies: Bodies, motion: MotionSources, diags: Diagnostics,
                 recordings: Mapping[str, RecordingProcessor]):
        self.table, self.bodies, self.motion, self.diags = table, bodies, motion, diags
        self.recordings = recordings
        # compile_path checks every tracker before any scene, into the same bag, which drops repeats:
        # checking one again here reports nothing new and keeps the program's wiring as it is.
        self.checker = Trackers(bodies, diags)
        self._trackers: dict[str, Tracker | None] = {}
        self.performers = Performers(diags)  # several garments on one recording (issue 16)

    def take(self, path: str, part: Tree, figure: str, body: Body, fps: float, scene: str = "") -> Samples | None:
        tok = part.children[0]
        assert isinstance(tok, Token)
        label, where = str(tok)[1:-1], span(path, tok)
        via = child(part, "via")
        suffix = Path(label).suffix.lower()
        markers = suffix in MARKER_FILES
        if suffix != RECORDING and not markers:
            if via is None:
                return self.motion.take(path, part, figure, body, fps)
            self.diags.error("E123", f"`via` is for `{RECORDING}` recordings and C3D or TRC markers; `{label}` is "
                             "a take already solved for a class", span(path, via), f"remove `via {via.children[0]}`, "
                             f"or take the `{RECORDING}` that `marionette record` wrote")
            return None
        start, offset = self.motion.start_frame(path, part), self.motion.offset_frames(path, part)
        if via is None:
            known = sorted(n for n, d in self.table.tracker.items() if self._class_of(d.tree) in body.lineage)
            what = ("a lab's marker file: it needs the marker set that names its points" if markers
                    else "a raw suit recording: it needs the tracker that was worn")
            self.diags.error("E122", f"take `{label}` is {what}", where, "add `via TRACKER` after the file name; "
                             + (f"trackers for {body.class_name}: {', '.join(known)}" if known
                                else f"declare one with `tracker NAME for {body.class_name} {{ ... }}`"))
            return None
        tracker = self._tracker(path, via.children[0], figure, body, markers)
        if tracker is None or start is None or offset is None:
            return None
        samples = self._processed(path, part, label, suffix, tracker, body, start, offset, fps, where, (scene, figure))
        # Worn garments are compared by the recording's resolved path, so only once it has been read.
        if samples is None or (not markers and not self.performers.wear(Path(path).parent / label, tracker, figure,
                                                                       span(path, via.children[0]))):
            return None
        return samples

    def _tracker(self, path: str, name_tok: Token, figure: str, body: Body, markers: bool) -> Tracker | None:
        name, where = str(name_tok), span(path, name_tok)
        decl = self.table.tracker.get(name)
        if decl is None:
            self.diags.error("E030", f"unknown tracker `{name}`", where, did_you_mean(name, self.table.tracker)
                             or "declare it: `tracker NAME for CLASS { calibration \"rig.json\" led ... }`")
            return None
        if name not in self._trackers:
            self._trackers[name] = self.checker.tracker(decl, self.table.body)
        tracker = self._trackers[name]
        if tracker is None:  # its own errors are reported where it is declared
            return None
        if tracker.class_name not in body.lineage:
            self.diags.error("E042", f"tracker {name} is for {tracker.class_name}; figure {figure} is a "
                             f"{body.class_name}", where, f"take it via a tracker declared `for {body.class_name}`"
                             + (f" or for one of {', '.join(body.lineage[1:])}" if len(body.lineage) > 1 else ""))
            return None
        if markers and not tracker.markers:
            self.diags.error("E127", f"tracker `{name}` declares no markers, so it cannot read a marker file",
                             where, f"add `marker NAME on SEGMENT at X Y Z` lines to tracker `{name}` at "
                             f"{decl.span.path}:{decl.span.line}, or take it via a marker set such as "
                             "std.markers' `plug_in_gait`")
            return None
        if not markers and not tracker.calibration:
            self.diags.error("E125", f"tracker `{name}` has no `calibration`, so its recordings cannot be "
                             "triangulated", where, f"add `calibration \"rig.json\"` (the rig `marionette "
                             f"calibrate` wrote) to tracker `{name}` at {decl.span.path}:{decl.span.line}")
            return None
        own = self.bodies.get(tracker.class_name)
        return tracker if own is None else tracker.bound_to(own, body)

    def _processed(self, path: str, part: Tree, label: str, suffix: str, tracker: Tracker, body: Body, start: int,
                   offset: int, fps: float, where: Span, here: tuple[str, str]) -> Samples | None:
        """Run the recording's processor, then sync, fill and check limits as for any take."""
        process = self.recordings.get(suffix)
        if process is None:
            self.diags.error("E126", f"take `{label}` via {tracker.name}: nothing here reads `{suffix}` "
                             "files", where, "compile through `marionette`, or pass the compiler "
                             "tracking's processors (`recordings=marionette_lang.tracking.RECORDINGS`)")
            return None
        try:
            result = process(Path(path).parent / label, tracker, body)
        except RecordingError as exc:
            self.diags.error("E126", f"take `{label}` via {tracker.name}: {exc}", where,
                             "the file's path is relative to this file" if suffix != RECORDING else
                             f"the recording's path is relative to this file, tracker `{tracker.name}`'s "
                             f"calibration to {tracker.path}")
            return None
        for warning in result.warnings:
            self.diags.warning("W122", f"take `{label}` via {tracker.name}: {warning}", where)
        angles, root_at, rate = result.angles, result.root_at, float(result.rate)
        assert angles.shape[1:] == (len(body.segments), 3) and root_at.shape == (len(angles), 3), "pipeline shapes"
        what = f"take `{label}`"
        at = getattr(result, "recorded_at", None)  # a processor from before issue 16 gives none
        if at is not None and child(part, "take_offset") is None and child(part, "start_at") is None:
            placed = self._in_sync(at, here, what, len(angles), rate, fps, where)
            if placed is None:
                return None
            start, offset = placed
        skip = self.motion.skip(path, part, offset, what, len(angles), rate, fps)
        if skip is None:
            return None
        angles = self.motion.filled(angles, label, body.names, where)[skip:]
        root_at = self.motion.filled(root_at[:, None], label, ("root translation",), where)[skip:, 0]
        # A processor promises angles within the limits; this checks the promise as for any take
        # (E096, or held with W096 under --clamp), so a processor that breaks it cannot slip through.
        held = self.motion.within_limits(angles, body, what, where, start, rate / fps)
        if held is None:
            return None
        return Samples("take", label, start, rate / fps, held, root_at, span(path, part),
                       Layer(driven_segments(tracker, body)))

    def _in_sync(self, at: RecordedAt, here: tuple[str, str], what: str, samples: int, rate: float, fps: float,
                 where: Span) -> tuple[int, int] | None:
        """(start, offset) that play a take performed in context where it was performed: its first
        sample at the scene frame the recorder wrote (at this scene's fps), frames before 0 skipped.
        Recorded for another scene or figure, it plays from frame 0 with W129 (docs/takes.md)."""
        if (at.scene, at.figure) != here:
            self.diags.warning("W129", f"{what} was performed as figure `{at.figure}` of scene `{at.scene}`, not "
                               f"`{here[1]}` of `{here[0]}`: its recorded start (scene frame {at.frame}) does not "
                               "apply, so it plays from frame 0", where, "write `from N` or `offset N` to place it "
                               f"by hand (`from {max(at.frame, 0)}` is where it was performed)")
            return 0, 0
        first = round(at.frame * fps / at.fps)
        if first >= 0:
            return first, 0
        if -first * rate / fps > samples - 1 + 1e-9:
            self.diags.error("E124", f"{what} ends {(samples - 1) / rate:g}s after its first frame, within the "
                             f"count-in: it was stopped before scene frame 0, where it was to begin", where,
                             "record it again and perform past the count-in, or write `offset 0` to play it anyway")
            return None
        return 0, -first

    @staticmethod
    def _class_of(tree: Tree) -> str:
        target = child(tree, "target")
        return str(target.children[0]) if target is not None else ""


def driven_segments(tracker: Tracker, body: Body) -> tuple[int, ...]:
    """What a take via `tracker` drives: the segments it binds, and the root when it places the root
    (a point on the root or on a zero-length segment at its origin, std.human's center hip). A
    garment of part of the body (the arms) leaves the root, and so the figure's place, to the layers
    below it (docs/motion.md, "What a source drives")."""
    bound = {g.segment for g in tracker.groups} | {d.segment for d in tracker.derived} | \
        {m.segment for m in tracker.markers}
    return tuple(sorted(bound | ({0} if places_root(body, bound) else set())))


def places_root(body: Body, bound: set[int]) -> bool:
    """Whether points on segments `bound` place the root: one on the root itself or on a zero-length
    segment sharing its origin (the per-segment solve's rule, tracking.solving.sparse)."""
    for s in bound:
        while s > 0 and body.segments[s].length == 0:
            s = body.segments[s].parent
        if s == 0:
            return True
    return False
