"""`marionette compile FILE [-o OUT] [--scene NAME] [--clamp] [--bake] [--force]`: write USD (.usda, .usdc, .usd).

The output path is checked before any work (E060, E061, and E069 for OUT being FILE itself, as
`compile self.usda` would be), and the file's estimated size against its disk's free space
before any frame is posed (E075); on success one line on stderr names the
file written, its scene, frames and figures (docs/cli.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marionette_lang.commands.options import compile_limits, farm, force, intermixed, load_scene, on_farm
from marionette_lang.compiler import budget
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit
from marionette_lang.core.ir import Scene
from marionette_lang.core.outputs import check_target, free_bytes, writable_folder

NAME = "compile"
HELP = "write USD (.usda, .usdc, .usd)"


def arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, nargs="+", metavar="FILE",
                        help="one or more sources; several compile as a batch (docs/farm.md)")
    parser.add_argument("-o", "--output", type=Path, metavar="OUT",
                        help="default: <stem>.usda beside FILE; for a batch a folder: <stem>.usda in it for each FILE")
    parser.add_argument("--scene", metavar="NAME", help="the scene to compile when the file has several")
    parser.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    parser.add_argument("--bake", action="store_true",
                        help="also write per-frame points, for consumers that read points and not transforms "
                             "(drops the per-segment transforms)")
    compile_limits(parser)
    force(parser)
    farm(parser)
    intermixed(parser)


def output_path(args: argparse.Namespace, diags: Diagnostics) -> Path | None:
    from marionette_lang.usd.writer import FORMATS

    out: Path = args.output if args.output is not None else args.file.with_suffix(".usda")
    if out.suffix.lower() not in FORMATS:
        diags.error("E060", f"cannot write `{out}`: unsupported extension `{out.suffix or '(none)'}`", None,
                    "write .usda (text), .usdc or .usd (binary crate)")
        return None
    if out.is_dir():
        diags.error("E061", f"cannot write `{out}`: it is a folder", None, "name a .usda, .usdc or .usd file")
        return None
    if not writable_folder(out, str(out), diags) or not check_target(out, [args.file], args.force, diags):
        return None
    return out


def fits_disk(scene: Scene, out: Path, bake: bool, diags: Diagnostics) -> bool:
    """Whether the file's estimated size (compiler.budget.output_bytes, an upper bound) fits the
    free space of its disk; E075 before any frame is posed if not."""
    need = budget.output_bytes(scene, text=out.suffix.lower() == ".usda", bake=bake)
    free = free_bytes(out)
    if free is None or need <= free:
        return True
    diags.error("E075", f"cannot write `{out}`: scene `{scene.name}` needs up to {budget.size(need)} there, and "
                f"its disk has {budget.size(free)} free", scene.span,
                "free some space, write to another disk, or write .usdc (binary, about a quarter of .usda)")
    return False


def run(args: argparse.Namespace) -> int:
    files: list[Path] = args.file
    if len(files) > 1 or on_farm(args):
        return _batch(args, files)
    args.file = files[0]
    diags = Diagnostics()
    out = output_path(args, diags)
    if out is None:
        diags.print()
        return Exit.INPUT_ERROR
    scene = load_scene(args, diags)
    if scene is not None and args.bake:
        from marionette_lang.usd.geometry import bake_fits

        scene = scene if bake_fits(scene, args.memory_budget, diags) else None
    if scene is not None and not fits_disk(scene, out, args.bake, diags):
        scene = None
    diags.print()
    if scene is None:
        return Exit.INPUT_ERROR
    from marionette_lang.usd.writer import write_scene

    try:
        write_scene(scene, out, bake=args.bake)
    except OSError as exc:
        print(f"error[E061]: cannot write `{out}`: {exc.strerror or exc}", file=sys.stderr)
        return Exit.INPUT_ERROR
    print(f"wrote {out} (scene {scene.name}: {scene.frame_count} frame{'s' * (scene.frame_count != 1)}, "
          f"{len(scene.figures)} figure{'s' * (len(scene.figures) != 1)})", file=sys.stderr)
    return Exit.OK


def _batch(args: argparse.Namespace, files: list[Path]) -> int:
    """Several sources, or a farm: a task per source (marionette_lang.farm)."""
    from marionette_lang.commands.options import batch_outputs, farm_where, refused
    from marionette_lang.farm.jobs.compile import compile_tasks
    from marionette_lang.farm.run import run_tasks

    outputs = batch_outputs(files, args.output, ".usda")
    if outputs is None or refused(outputs, files, args):
        return Exit.INPUT_ERROR
    tasks = compile_tasks(files, outputs, args.scene, args.clamp, args.bake,
                          (args.memory_budget, args.max_points, args.allow_outside_root))
    summary = run_tasks(tasks, farm_where(args), "compile", quiet=len(tasks) > 1)
    return Exit.OK if summary is not None and not summary.failed else Exit.INPUT_ERROR
