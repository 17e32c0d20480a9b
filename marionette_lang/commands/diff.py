"""`marionette diff OLD NEW` and git's external-diff calling convention (`--git`), on the engine in
diff/ (docs/diff.md).

Exit status, as diff(1) has it: 0 the versions mean the same, 1 they differ, 2 trouble (a
side that cannot be read or compiled, wrong usage). Under `--git` it is 0 whatever the
result, because git stops at an external diff that exits non-zero; a version that does not
compile there gets a one-line note and a plain text diff instead, so `git diff` goes on.

The engine (comparison, snapshots, git, the runtime for `--motion`) is imported by `run`, so
`marionette check` does not pay for it.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING

from marionette_lang.commands.options import allow_outside_root
from marionette_lang.core.diagnostics import Diagnostics

if TYPE_CHECKING:
    from marionette_lang.diff.snapshot import Snapshot
    from marionette_lang.diff.sources import Side

NAME = "diff"
HELP = "a semantic diff of two versions (files or REV:path from git)"
# diff(1)'s statuses, not Exit's: 1 "they differ" is no input error, 2 "trouble" is any failure.
SAME, DIFFERENT, TROUBLE = 0, 1, 2
GIT_ARGS = (7, 9)  # path old-file old-hex old-mode new-file new-hex new-mode [new-path similarity]
USAGE = ("marionette diff [--motion [--plot OUT]] [--clamp] [--allow-outside-root] OLD NEW\n"
         "       marionette diff --git [--allow-outside-root] PATH OLD-FILE OLD-HEX OLD-MODE NEW-FILE NEW-HEX NEW-MODE")


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.usage = USAGE
    parser.description = ("Each side is a file or REV:path (read with `git show`). Exit status: 0 same, "
                          "1 different, 2 trouble. See docs/diff.md.")
    parser.add_argument("sides", nargs="+", metavar="SIDE", help="OLD and NEW: a file or REV:path")
    parser.add_argument("--motion", action="store_true",
                        help="also report each joint's largest world-space deviation per scene and figure")
    parser.add_argument("--plot", type=Path, metavar="OUT",
                        help="with --motion: draw each joint's deviation over time to OUT (.png or .svg; "
                             "the data beside it as OUT.csv)")
    parser.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    parser.add_argument("--git", action="store_true", help="be git's external diff driver (docs/diff.md)")
    allow_outside_root(parser)


def run(args: argparse.Namespace) -> int:
    from marionette_lang.diff.sources import SourceError, from_argument

    n = len(args.sides)
    if args.git or n in GIT_ARGS:
        if n not in (1, *GIT_ARGS):
            return _usage(f"--git takes git's 7 (or 9) arguments, not {n}")
        return _git_driver(args)
    if n != 2:
        return _usage(f"diff takes OLD and NEW, not {n} argument{'s' * (n != 1)}")
    if args.plot is not None and not args.motion:
        return _usage("--plot draws the motion's deviation: give --motion too")
    with ExitStack() as stack:
        try:
            sides = [from_argument(arg, stack) for arg in args.sides]
        except SourceError as exc:
            print(f"marionette: error: {exc}", file=sys.stderr)
            return TROUBLE
        pair = _compile(sides, args.clamp, args.allow_outside_root)
        if isinstance(pair, Diagnostics):
            pair.print()
            return TROUBLE
        lines = _lines(*pair, args.motion)
        if args.plot is not None and not _plot(pair, args.plot):
            return TROUBLE
    for line in lines:
        print(line)
    return DIFFERENT if lines else SAME


def _plot(pair: tuple[Snapshot, Snapshot], out: Path) -> bool:
    """`--plot OUT`: the deviation per joint over time (graphs.deviation); False after saying why not."""
    from marionette_lang.core.outputs import writable_folder
    from marionette_lang.graphs.deviation import write_deviation_plot
    from marionette_lang.graphs.draw import FORMATS

    diags = Diagnostics()
    if out.suffix.lower() not in FORMATS:
        diags.error("E077", f"cannot write `{out}`: a plot is .png or .svg, not `{out.suffix or '(none)'}`", None,
                    "for example --plot deviation.png")
    if not diags.has_errors and writable_folder(out, str(out), diags):
        table = write_deviation_plot(pair[0].program.scenes, pair[1].program.scenes, out)
        print(f"wrote {out} and {table}", file=sys.stderr)
        return True
    diags.print()
    return False


def _usage(message: str) -> int:
    print(f"usage: {USAGE}\nmarionette: error: {message}", file=sys.stderr)
    return TROUBLE


def _compile(sides: list[Side], clamp: bool, outside_root: bool) -> tuple[Snapshot, Snapshot] | Diagnostics:
    """Both snapshots, or every diagnostic of both sides (errors in either side are trouble)."""
    from marionette_lang.diff.snapshot import EMPTY, snapshot
    from marionette_lang.diff.sources import relabel
    from marionette_lang.tracking import RECORDINGS

    diags = Diagnostics()
    snaps = [EMPTY if side.path is None else snapshot(side.path, diags, clamp, outside_root, recordings=RECORDINGS)
             for side in sides]
    if diags.has_errors or snaps[0] is None or snaps[1] is None:
        return relabel(diags, sides)
    return snaps[0], snaps[1]


def _lines(old: Snapshot, new: Snapshot, motion: bool) -> list[str]:
    from marionette_lang.diff.compare import compare
    from marionette_lang.diff.motion import motion_lines

    return compare(old, new) + (motion_lines(old, new) if motion else [])


def _git_driver(args: argparse.Namespace) -> int:
    import difflib

    from marionette_lang.diff.sources import SourceError, from_git_driver

    if len(args.sides) == 1:
        print(f"* Unmerged path {args.sides[0]}")
        return SAME
    path, old_file, _, _, new_file, *_ = args.sides
    new_path = args.sides[7] if len(args.sides) == 9 else path
    print(f"diff --marionette a/{path} b/{new_path}")
    with ExitStack() as stack:
        try:
            sides = [from_git_driver(path, old_file, "a", stack), from_git_driver(new_path, new_file, "b", stack)]
        except (SourceError, OSError) as exc:
            print(f"marionette diff: cannot read {path}: {exc}")
            return SAME
        pair = _compile(sides, args.clamp, args.allow_outside_root)
        if isinstance(pair, Diagnostics):
            first = pair.errors[0] if pair.errors else None
            where = f"{first.span.path}:{first.span.line}: " if first and first.span else ""
            message = first.message.split("\n")[0] if first else "errors"  # the header line (E133 has details)
            print(f"marionette diff: no semantic diff ({where}{message}); text diff:")
            try:
                old, new = sides[0].text().splitlines(), sides[1].text().splitlines()
            except SourceError as exc:
                print(f"marionette diff: cannot read {path}: {exc}")
                return SAME
            for line in difflib.unified_diff(old, new, f"a/{path}", f"b/{new_path}", lineterm=""):
                print(line)
            return SAME
        lines = _lines(*pair, args.motion)
    for line in lines or ["(no semantic changes)"]:
        print(line)
    return SAME
