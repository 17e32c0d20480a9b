"""`marionette solve TAKE --tracker NAME FILE -o take.npz`: a recorded take to joint angles.

TAKE is a suit's `.mtake`, or a lab's `.c3d` or `.trc` markers through the tracker's marker set
(the whole-body solver, tracking.solving.markers); only the tracker and its class are compiled.

FILE declares the tracker (and the class it is for); the take is run through the offline
pipeline (tracking.pipeline) and written as an angles take (docs/takes.md) at the take's own
rate, which any scene can then `take "take.npz"`, resampled to its fps. OUT is checked before any
work: not TAKE or FILE, and not read-only unless --force. `--report DIR` also writes plots and an
index page of the solve (marionette_lang.report); matplotlib is imported only then.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from marionette_lang.commands.options import farm, force, intermixed, load_tracker, on_farm, refused
from marionette_lang.core.exits import Exit

MARKER_FILES = (".c3d", ".trc")  # a lab's markers, solved by the whole-body solver (issue 14)

if TYPE_CHECKING:  # numpy and the pipeline are imported by `run`, not by `marionette --help`
    from marionette_lang.core.ir import Body, Tracker
    from marionette_lang.tracking.solving.pipeline import Processed

NAME = "solve"
HELP = "a recorded .mtake, or a lab's .c3d/.trc markers, through a tracker to an angles take"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("take", type=Path, nargs="+", metavar="TAKE",
                        help="a .mtake recording, or a .c3d or .trc marker file; several solve as a batch "
                             "(docs/farm.md)")
    parser.add_argument("--tracker", required=True, metavar="NAME", help="the tracker declared in FILE")
    parser.add_argument("file", type=Path, metavar="FILE", help="the source file declaring the tracker")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.npz",
                        help="the take to write; for a batch a folder: <stem>.npz in it for each TAKE")
    parser.add_argument("--report", type=Path, metavar="DIR",
                        help="also write plots of residuals, gaps and joint angles and an index.html into DIR "
                             "(a DIR that is not an earlier report is replaced only with --force)")
    parser.add_argument("--species", metavar="NAME",
                        help="solve on this species' dimensions (one of the tracker's class, such as the one "
                             "`calibrate-subject` wrote); default: the class's own")
    parser.add_argument("--clamp", action="store_true", help=argparse.SUPPRESS)
    force(parser)
    farm(parser)
    intermixed(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.core.take import save_take
    from marionette_lang.tracking.solving.pipeline import PipelineError, process_take, solved_take, species_body

    takes: list[Path] = args.take
    if len(takes) > 1 or on_farm(args):
        return _batch(args, takes)
    args.take = takes[0]
    if args.output.suffix != ".npz" or not args.output.parent.is_dir():
        print(f"{args.output}: error: name a .npz file in an existing folder", file=sys.stderr)
        return Exit.INPUT_ERROR
    if refused([args.output] + ([args.report] if args.report else []), [args.take, args.file], args):
        return Exit.INPUT_ERROR
    if args.report and _report_refused(args):
        return Exit.INPUT_ERROR
    loaded = load_tracker(args)
    if loaded is None:
        return Exit.INPUT_ERROR
    program, tracker, body = loaded
    try:
        body = species_body(program, body, args.species)
    except PipelineError as exc:
        print(f"{args.file}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    if args.take.suffix.lower() in MARKER_FILES:
        return _markers(args, tracker, body)
    try:
        out = process_take(args.take, tracker, body)
    except PipelineError as exc:
        print(f"{args.take}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    for text in out.warnings:
        print(f"{args.take}: warning: {text}", file=sys.stderr)
    save_take(args.output, solved_take(out, tracker, body, f"marionette solve {Path(args.take).name} --tracker "
                                       f"{tracker.name}"))
    print(f"wrote {args.output}: {len(out.angles)} frames at {out.rate:g} Hz, {out.lost} lost frames filled, "
          f"{out.seen:.0%} of group samples seen", file=sys.stderr)
    if args.report:
        _report(args, out, tracker, body)
    return Exit.OK


def _markers(args: argparse.Namespace, tracker: Tracker, body: Body) -> int:
    """A lab's C3D or TRC file through the tracker's marker set (tracking.solving.markers)."""
    from marionette_lang.core.ir import RecordingError
    from marionette_lang.core.take import Take, save_take
    from marionette_lang.tracking.solving.markers import solve_markers

    if not tracker.markers:
        print(f"{args.file}: error: tracker `{tracker.name}` declares no markers, so it cannot read "
              f"`{args.take.name}` (add `marker NAME on SEGMENT at X Y Z` lines)", file=sys.stderr)
        return Exit.INPUT_ERROR
    try:
        out = solve_markers(args.take, tracker, body)
    except RecordingError as exc:
        print(f"{args.take}: error: {exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    import numpy as np

    for text in out.warnings:
        print(f"{args.take}: warning: {text}", file=sys.stderr)
    fit = out.fit
    save_take(args.output, Take("angles", out.rate, body.names, body.class_name, out.angles, out.root_at,
                                source=f"marionette solve {args.take.name} --tracker {tracker.name}",
                                meta={"marker_rms_mm": f"{fit.rms * 1000:.2f}",
                                      "marker_max_mm": f"{fit.max * 1000:.2f}"}))
    seen = float(np.isfinite(out.observed).all(axis=-1).mean())
    print(f"wrote {args.output}: {len(out.angles)} frames at {out.rate:g} Hz, {len(tracker.markers)} markers "
          f"({seen:.0%} of samples seen), residual RMS {fit.rms * 1000:.1f} mm, max {fit.max * 1000:.1f} mm",
          file=sys.stderr)
    if args.report:
        from marionette_lang.report import write_report

        summary = write_report(args.report, rate=out.rate, joint_names=body.names, angles=out.angles,
                               limits=[s.limits for s in body.segments], marker_names=out.markers.names,
                               residuals=fit.residuals, gaps=np.isfinite(out.observed).all(-1),
                               parents=[s.parent for s in body.segments],
                               title=f"{args.take.name} via {tracker.name}")
        print(f"wrote {args.report / 'index.html'}: residuals {summary.rms * 1e3:.1f} mm RMS, "
              f"{summary.max * 1e3:.1f} mm max, {len(summary.contacts)} joint limits reached", file=sys.stderr)
    return Exit.OK


def _report_refused(args: argparse.Namespace) -> bool:
    """Whether `--report DIR` may not be written (report.problem), checked before any work."""
    from marionette_lang.report import problem

    why = problem(args.report, [args.take, args.file, args.output], args.force)
    if why:
        print(f"{args.report}: error: cannot write the report: {why}", file=sys.stderr)
    return why is not None


def _report(args: argparse.Namespace, out: Processed, tracker: Tracker, body: Body) -> None:
    """The report of the solved take: each LED group is a marker, seen where it was triangulated,
    its residual the distance from its measured point to the solved figure's joint."""
    import numpy as np

    from marionette_lang.report import write_report
    from marionette_lang.tracking.solving.pipeline import group_residuals

    summary = write_report(args.report, rate=out.rate, joint_names=body.names, angles=out.angles,
                           limits=[s.limits for s in body.segments],
                           marker_names=[body.names[g.segment] for g in tracker.groups],
                           residuals=group_residuals(out, tracker, body), gaps=np.isfinite(out.observed).all(-1),
                           parents=[s.parent for s in body.segments],
                           title=f"{Path(args.take).name} via {tracker.name}")
    print(f"wrote {args.report / 'index.html'}: residuals {summary.rms * 1e3:.1f} mm RMS, "
          f"{summary.max * 1e3:.1f} mm max, {len(summary.contacts)} joint limits reached", file=sys.stderr)


def _batch(args: argparse.Namespace, takes: list[Path]) -> int:
    """Several takes, or a farm: a task per take (marionette_lang.farm)."""
    from marionette_lang.commands.options import batch_outputs, farm_where
    from marionette_lang.farm.jobs.solve import solve_tasks
    from marionette_lang.farm.run import run_tasks

    if args.report:
        print(f"{args.report}: error: --report writes one take's report; solve the takes one by one for it",
              file=sys.stderr)
        return Exit.INPUT_ERROR
    outputs = batch_outputs(takes, args.output, ".npz")
    if outputs is None or refused(outputs, [*takes, args.file], args):
        return Exit.INPUT_ERROR
    tasks = solve_tasks(takes, outputs, args.file, args.tracker, args.species)
    summary = run_tasks(tasks, farm_where(args), "solve", quiet=len(tasks) > 1)
    return Exit.OK if summary is not None and not summary.failed else Exit.INPUT_ERROR
