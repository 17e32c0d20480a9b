"""`marionette calibrate-subject TRIAL --tracker NAME FILE -o SUBJECT.mar`: fit a subject (issue 14).

TRIAL is a lab's C3D or TRC file of the subject standing in the class's rest pose (the frames of
`--static`, by default the first) and then moving each joint; NAME is a marker set declared in (or
used by) FILE, such as std.markers' `plug_in_gait`. The subject's segment lengths and every
marker's offset are fitted together (runtime.solve.subject, docs/subject-calibration.md), and
written as source: `species SUBJECT : CLASS { ... }` with the lengths and `tracker SUBJECT_markers`
with the offsets, which `take "trial.c3d" via SUBJECT_markers` then plays on `figure f : SUBJECT`.
Only the tracker and its class are compiled; OUT is checked before any work.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from marionette_lang.commands.options import force, load_tracker, refused
from marionette_lang.core.exits import Exit

if TYPE_CHECKING:  # numpy and the solver are imported by `run`, not by `marionette --help`
    from marionette_lang.core.ir import Body, Tracker
    from marionette_lang.runtime.solve.subject import SubjectFit

NAME = "calibrate-subject"
HELP = "fit a subject's segment lengths and marker offsets to a lab's trial, written as a species"
GROUPINGS = ("segment", "chain", "body")
MAX_FRAMES = 200
_NAME = re.compile(r"[a-z_][a-z0-9_]*\Z")


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("trial", type=Path, metavar="TRIAL", help="a .c3d or .trc file of the subject")
    parser.add_argument("--tracker", required=True, metavar="NAME", help="the marker set, declared in FILE")
    parser.add_argument("file", type=Path, metavar="FILE", help="the source file declaring (or using) the tracker")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="SUBJECT.mar")
    parser.add_argument("--species", metavar="NAME", help="the species' name (default: OUT's stem)")
    parser.add_argument("--static", default="0", metavar="A..B",
                        help="the frames (from 0) where the subject stands in the rest pose (default 0)")
    parser.add_argument("--frames", type=int, default=MAX_FRAMES, metavar="N",
                        help=f"fit at most N frames, evenly spread over the trial, the static ones kept "
                             f"(default {MAX_FRAMES}: the offsets and lengths are shared, so more frames "
                             "add time, not much information)")
    parser.add_argument("--grouping", choices=GROUPINGS, default="segment",
                        help="which segments share a length scale: each its own, a limb's chain, or one")
    parser.add_argument("--symmetric", action="store_true", help="left and right share their scales")
    force(parser)


def _frames(text: str, count: int) -> list[int] | None:
    """`A` or `A..B` within 0..count-1, or None."""
    first, _, last = text.partition("..")
    if not (first.isdigit() and (not last or last.isdigit())):
        return None
    a, b = int(first), int(last or first)
    return list(range(a, b + 1)) if a <= b < count else None


def run(args: argparse.Namespace) -> int:
    from marionette_lang.core.ir import RecordingError
    from marionette_lang.core.outputs import write_text_atomic

    species = args.species or args.output.stem.replace("-", "_").lower()
    if not _NAME.match(species):
        print(f"{args.output}: error: `{species}` is not a species name (lowercase letters, digits, `_`); "
              "give one with --species NAME", file=sys.stderr)
        return Exit.INPUT_ERROR
    if args.output.suffix != ".mar" or not args.output.parent.is_dir():
        print(f"{args.output}: error: name a .mar file in an existing folder", file=sys.stderr)
        return Exit.INPUT_ERROR
    if args.trial.suffix.lower() not in (".c3d", ".trc"):
        print(f"{args.trial}: error: a subject is calibrated from a .c3d or .trc marker file", file=sys.stderr)
        return Exit.INPUT_ERROR
    if refused([args.output], [args.trial, args.file], args):
        return Exit.INPUT_ERROR
    loaded = load_tracker(args)
    if loaded is None:
        return Exit.INPUT_ERROR
    _, tracker, body = loaded
    if not tracker.markers:
        print(f"{args.file}: error: tracker `{tracker.name}` declares no markers (add `marker NAME on SEGMENT "
              "at X Y Z` lines)", file=sys.stderr)
        return Exit.INPUT_ERROR
    try:
        text, fit = _calibrated(args, tracker, body, species)
    except RecordingError as exc:
        print(f"{args.trial}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    write_text_atomic(args.output, text)
    print(f"wrote {args.output}: species {species} : {body.class_name} and tracker {species}_markers from "
          f"{len(fit.angles)} frames, marker residual RMS {fit.rms * 1000:.1f} mm, max {fit.max * 1000:.1f} mm",
          file=sys.stderr)
    return Exit.OK


def _calibrated(args: argparse.Namespace, tracker: Tracker, body: Body, species: str) -> tuple[str, SubjectFit]:
    """The subject's source text and its fit; RecordingError on a trial that cannot be used."""
    import numpy as np

    from marionette_lang.core.ir import RecordingError
    from marionette_lang.interchange.subject_source import subject_source
    from marionette_lang.runtime.solve.subject import calibrate_subject
    from marionette_lang.tracking.solving.markers import marker_model, observed_markers, read_points, upright

    take = read_points(args.trial)
    observed, lacking = observed_markers(take, tracker)
    if len(lacking) == len(tracker.markers):
        raise RecordingError(f"none of tracker `{tracker.name}`'s markers is in the file")
    static = _frames(args.static, len(observed))
    if static is None:
        raise RecordingError(f"--static {args.static} is not a frame or A..B range within 0..{len(observed) - 1}")
    if args.frames < len(static) + 1:
        raise RecordingError(f"--frames {args.frames}: fit at least the static frames and one more")
    moving = [f for f in range(len(observed)) if f not in set(static)]
    keep = np.linspace(0, len(moving) - 1, min(len(moving), args.frames - len(static))).round().astype(int)
    frames = sorted(static + [moving[k] for k in np.unique(keep)])
    fit = calibrate_subject(body, marker_model(tracker), upright(observed, tracker)[frames],
                            static=[frames.index(f) for f in static], grouping=args.grouping,
                            symmetric=args.symmetric)
    std = Path(body.span.path).resolve() == (Path(__file__).resolve().parent.parent / "std" / "human.mar")
    # The class comes from std.human, or from FILE (which declares the tracker, so sees its class).
    use = "std.human" if std else f"\"{_relative(args.file, args.output)}\""
    text = subject_source(fit, species, body.class_name, f"{species}_markers",
                          labels=[m.label for m in tracker.markers], use=use)
    if tracker.up != "z":
        text = text.replace(f"tracker {species}_markers for {body.class_name} {{\n",
                            f"tracker {species}_markers for {body.class_name} {{\n  up {tracker.up}\n", 1)
    return text, fit


def _relative(source: Path, output: Path) -> str:
    import os

    return Path(os.path.relpath(Path(source).resolve(), output.resolve().parent)).as_posix()
