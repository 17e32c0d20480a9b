"""What several commands share: the parser whose usage errors exit 2, argument types, the
compile limits (`--memory-budget`, `--max-points`, `--allow-outside-root`) and loading the
scene they name.

`cli.py` imports this module for its `Parser` on every run, `marionette --help` included, so the
compiler and tracking are imported by the functions that need them, not here.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit

if TYPE_CHECKING:  # the scene's types import numpy, which `marionette --help` and `new` do without
    from marionette_lang.core.ir import Body, Program, Scene, Tracker
    from marionette_lang.farm.cluster import Where

OUTSIDE_ROOT_HELP = "let `use` reach files outside the project root (docs/modules.md)"
FORCE_HELP = "replace an output that is read-only (an input is never replaced)"


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 on usage errors, as SPEC wants
        self.print_usage(sys.stderr)
        self.exit(Exit.USAGE, f"marionette: error: {message}\n")


def _positive(text: str, what: str, low: str) -> int:
    """A positive whole number for an option, or argparse's usage error saying what it counts."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a whole number of {what}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{low}, not {value}")
    return value


def byte_count(text: str) -> int:
    """`--memory-budget BYTES`: a positive whole number of bytes."""
    return _positive(text, "bytes", "the memory budget must be positive")


def factor(text: str) -> float:
    """`--scale K`: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a number") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"the scale must be a positive number, not {text}")
    return value


def allow_outside_root(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--allow-outside-root", action="store_true", help=OUTSIDE_ROOT_HELP)


def compile_limits(parser: argparse.ArgumentParser) -> None:
    """The options of every command that compiles a scene (check, compile, render, preview,
    export bvh), after its own; the defaults shown are the environment's."""
    from marionette_lang.compiler.budget import memory_budget_from_env
    from marionette_lang.compiler.styles import max_points_from_env

    parser.add_argument("--memory-budget", type=byte_count, metavar="BYTES", default=None,
                        help=f"largest runtime memory a scene may need (default {memory_budget_from_env()})")
    parser.add_argument("--max-points", type=byte_count, metavar="N", default=None,
                        help=f"largest cloud a figure may have (default {max_points_from_env()})")
    allow_outside_root(parser)


def force(parser: argparse.ArgumentParser) -> None:
    """`--force` of every command that writes an output (docs/cli.md, "Outputs")."""
    parser.add_argument("--force", action="store_true", help=FORCE_HELP)


def refused(targets: list[Path], sources: list[Path], args: argparse.Namespace, folders: bool = True) -> bool:
    """Whether an output must not be written: its folder is missing or not writable (E061; not
    checked when not `folders`), it is an input (E069), or it is read-only without --force (E061;
    `core.outputs.check_targets`). The diagnostics are printed; stale temporary files of the
    outputs' killed writers are removed when all may be written."""
    from marionette_lang.core.outputs import check_targets, writable_folder

    diags = Diagnostics()
    writable = not folders or all([writable_folder(t, str(t), diags) for t in targets])
    if writable and check_targets(targets, sources, args.force, diags):
        return False
    diags.print()
    return True


def worker_count(text: str) -> int:
    """`--workers N`: a positive whole number of worker processes."""
    return _positive(text, "workers", "--workers needs at least one worker")


def farm(parser: argparse.ArgumentParser) -> None:
    """`--workers N` and `--cluster ADDRESS` of the commands whose work runs as farm tasks
    (docs/farm.md); without either the work runs in this process and Dask is not imported."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=worker_count, metavar="N",
                       help="run the tasks on a local Dask cluster of N worker processes (docs/farm.md)")
    group.add_argument("--cluster", metavar="ADDRESS",
                       help="run the tasks on an existing Dask cluster: tcp://HOST:8786, or a scheduler file")


def farm_where(args: argparse.Namespace) -> Where:
    """Where `--workers`/`--cluster` ask the tasks to run (in process when neither is given)."""
    from marionette_lang.farm.cluster import Where

    return Where(workers=args.workers, cluster=args.cluster)


def on_farm(args: argparse.Namespace) -> bool:
    return args.workers is not None or args.cluster is not None


def intermixed(parser: argparse.ArgumentParser) -> None:
    """Let positionals come after options, as in `solve a.mtake b.mtake --tracker T FILE`: argparse
    alone gives the first run of positionals to the first ones and refuses the rest. The command's
    parser reads its arguments as `parse_known_intermixed_args` does (every option first, then the
    positionals in order), which needs no mutually exclusive group holding a positional."""
    plain = parser.parse_known_args

    def parse(args=None, namespace=None):  # type: ignore[no-untyped-def]
        parser.parse_known_args = plain  # type: ignore[method-assign]  # intermixed calls it twice inside
        try:
            return parser.parse_known_intermixed_args(args, namespace)
        finally:
            parser.parse_known_args = parse  # type: ignore[method-assign]

    parser.parse_known_args = parse  # type: ignore[method-assign]


def batch_outputs(inputs: list[Path], output: Path | None, suffix: str) -> list[Path] | None:
    """The output of each input of a batch: `OUT/<stem><suffix>` when OUT is a folder (or ends in
    `/`), OUT itself for a single input, else `<stem><suffix>` beside each. None after printing
    why when that cannot be (several inputs and a file OUT, a missing folder, two inputs one name)."""
    diags = Diagnostics()
    folder = output is not None and (output.is_dir() or str(output).endswith(("/", "\\")))
    if output is not None and folder:
        if not output.is_dir():
            diags.error("E061", f"cannot write into `{output}`: it does not exist", None, "create the folder first")
            diags.print()
            return None
        outputs = [output / f"{i.stem}{suffix}" for i in inputs]
    elif output is not None:
        if len(inputs) > 1:
            diags.error("E061", f"cannot write {len(inputs)} inputs to the one file `{output}`", None,
                        "name a folder with -o DIR/")
            diags.print()
            return None
        outputs = [output]
    else:
        outputs = [i.with_suffix(suffix) for i in inputs]
    seen: dict[str, Path] = {}
    for source, out in zip(inputs, outputs, strict=True):
        key = str(out.resolve())
        if key in seen:
            diags.error("E061", f"cannot write `{out}` twice: `{seen[key]}` and `{source}` both give it", None,
                        "write them into separate folders")
        seen.setdefault(key, source)
    if diags.has_errors:
        diags.print()
        return None
    return outputs


def source_and_output(parser: argparse.ArgumentParser, suffix: str) -> None:
    """FILE and `-o OUT<suffix>` of `import bvh`, `import c3d` and `export bvh`."""
    parser.add_argument("file", type=Path, metavar="FILE")
    parser.add_argument("-o", "--output", type=Path, metavar=f"OUT{suffix}",
                        help=f"default: <stem>{suffix} beside FILE")


def bvh_conventions(parser: argparse.ArgumentParser) -> None:
    """How a BVH file's numbers read as metres, for `import bvh` and `export bvh` (docs/interchange.md)."""
    from marionette_lang.interchange.bvh_import import UNITS

    parser.add_argument("--length-unit", choices=tuple(UNITS), default="cm", help="the BVH's length unit (default cm)")
    parser.add_argument("--up", choices=("y", "z"), default="y", help="the BVH's up axis (default y)")
    parser.add_argument("--scale", type=factor, default=1.0, metavar="K",
                        help="an extra factor: metres = value x unit x K (CMU files: --length-unit m --scale 0.056444)")


def load_scene(args: argparse.Namespace, diags: Diagnostics) -> Scene | None:
    """Compile `args.file` with the compile limits and pick its scene (`--scene`, or the file's only
    one); None on errors. What compile, render, preview and export bvh start from; the caller
    prints `diags`."""
    from marionette_lang.compiler import load_program
    from marionette_lang.tracking import RECORDINGS

    loaded = load_program(args.file, diags, scene=args.scene, clamp=args.clamp, memory_budget=args.memory_budget,
                          max_points=args.max_points, allow_outside_root=args.allow_outside_root,
                          recordings=RECORDINGS)
    return None if loaded is None else loaded[1]


def load_tracker(args: argparse.Namespace) -> tuple[Program, Tracker, Body] | None:
    """`args.file`'s tracker `args.tracker`, the class it is for and the program; None after printing
    why. Only the tracker and its class are compiled: a scene of the file that plays the very take
    the command is about to write must not stop it (`solve`, `calibrate-subject`)."""
    from marionette_lang.compiler import compile_path
    from marionette_lang.tracking import RECORDINGS
    from marionette_lang.tracking.solving.pipeline import PipelineError, named_tracker

    diags = Diagnostics()
    program = compile_path(args.file, diags, recordings=RECORDINGS, scenes=False)
    diags.print()
    if program is None:
        return None
    try:
        tracker, body = named_tracker(program, args.tracker)
    except PipelineError as exc:
        print(f"{args.file}: error: {exc}", file=sys.stderr)
        return None
    return program, tracker, body
