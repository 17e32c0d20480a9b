"""The `marionette` command (SPEC section 7).

Exit status: 0 success, 1 the input has errors, 2 wrong usage, 3 internal error.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from marionette_lang import __version__, compiler
from marionette_lang.compiler import compile_path, memory_budget_from_env
from marionette_lang.compiler.styles import max_points_from_env
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Program, Scene
from marionette_lang.core.names import did_you_mean
from marionette_lang.core.outputs import writable_folder
from marionette_lang.interchange.bvh_import import UNITS
from marionette_lang.tracking import RECORDINGS

OK, INPUT_ERROR, USAGE, INTERNAL = 0, 1, 2, 3


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 on usage errors, as SPEC wants
        self.print_usage(sys.stderr)
        self.exit(USAGE, f"marionette: error: {message}\n")


def byte_count(text: str) -> int:
    """`--memory-budget BYTES`: a positive whole number of bytes."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a whole number of bytes") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"the memory budget must be positive, not {value}")
    return value


def factor(text: str) -> float:
    """`--scale K`: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"`{text}` is not a number") from None
    if not 0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"the scale must be a positive number, not {text}")
    return value


def _interchange(sub: argparse._SubParsersAction) -> list[argparse.ArgumentParser]:
    """`import bvh`, `import c3d`, `export bvh` (SPEC section 9, docs/interchange.md).

    Returns the ones that compile a scene, which take the memory options like `compile`."""
    imp = sub.add_parser("import", help="BVH motion to a class and a take; C3D markers to a take")
    formats = imp.add_subparsers(dest="format", required=True, parser_class=Parser)
    bvh = formats.add_parser("bvh", help="write OUT.mar (a class and a scene) and its take OUT.npz")
    c3d = formats.add_parser("c3d", help="write the markers as a points take OUT.npz")
    exp = sub.add_parser("export", help="a compiled figure's motion as BVH")
    out = exp.add_subparsers(dest="format", required=True, parser_class=Parser).add_parser(
        "bvh", help="write one figure of a scene as OUT.bvh")
    for p, suffix in ((bvh, ".mar"), (c3d, ".npz"), (out, ".bvh")):
        p.add_argument("file", type=Path, metavar="FILE")
        p.add_argument("-o", "--output", type=Path, metavar=f"OUT{suffix}", help=f"default: <stem>{suffix} beside FILE")
    for p in (bvh, out):
        p.add_argument("--length-unit", choices=tuple(UNITS), default="cm", help="the BVH's length unit (default cm)")
        p.add_argument("--up", choices=("y", "z"), default="y", help="the BVH's up axis (default y)")
        p.add_argument("--scale", type=factor, default=1.0, metavar="K",
                       help="an extra factor: metres = value x unit x K (CMU files: --length-unit m --scale 0.056444)")
    c3d.add_argument("--up", choices=("z", "y"), default="z", help="the lab's up axis (default z, kept as recorded)")
    out.add_argument("--scene", metavar="NAME", help="the scene to export when the file has several")
    out.add_argument("--figure", metavar="NAME", help="the figure to export when the scene has several")
    out.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    return [out]


def _fmt_parser(sub: argparse._SubParsersAction) -> None:
    """`fmt` (docs/fmt.md), declared here: its module, format.command, imports the whole formatter."""
    p = sub.add_parser("fmt", help="canonical formatting, comments kept")
    p.add_argument("files", nargs="+", type=Path, metavar="FILE", help="a .mar file, or a folder of them")
    p.add_argument("--check", action="store_true",
                   help="write nothing; name each file that would change and exit 1 if any would")
    p.add_argument("--diff", action="store_true", help="write nothing; print a unified diff of the changes")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="marionette", description="Compile marionette scene files to animated USD.")
    parser.add_argument("--version", action="version", version=f"marionette {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    check = sub.add_parser("check", help="parse and validate, print diagnostics")
    check.add_argument("files", nargs="+", type=Path, metavar="FILE")
    check.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    comp = sub.add_parser("compile", help="write USD (.usda, .usdc, .usd)")
    comp.add_argument("file", type=Path, metavar="FILE")
    comp.add_argument("-o", "--output", type=Path, metavar="OUT", help="default: <stem>.usda beside FILE")
    comp.add_argument("--scene", metavar="NAME", help="the scene to compile when the file has several")
    comp.add_argument("--clamp", action="store_true", help="clamp out-of-limit angles with a warning")
    comp.add_argument("--bake", action="store_true",
                      help="also write per-frame points for consumers without skinning (drops the skel binding)")
    rend = sub.add_parser("render", help="offscreen frames through OpenImageIO")
    rend.add_argument("file", type=Path, metavar="FILE")
    rend.add_argument("-o", "--output", required=True, metavar="OUT",
                      help="an image path; #### is replaced by the zero-padded frame number")
    rend.add_argument("--scene", metavar="NAME")
    rend.add_argument("--clamp", action="store_true")
    rend.add_argument("--frames", metavar="A..B", help="default: the scene's frames")
    rend.add_argument("--size", metavar="WxH", default="640x480")
    rend.add_argument("--style", choices=("stick", "cloud"), help="default: each figure's own style")
    rend.add_argument("--camera", metavar="NAME", help="default: the scene's first camera")
    rend.add_argument("--traces", action="store_true", help="draw joint trajectories over the frames")
    rend.add_argument("--sheet", type=int, metavar="N", help="write one contact sheet of N frames")
    prev = sub.add_parser("preview", help="interactive PyVista window with a timeline")
    prev.add_argument("file", type=Path, metavar="FILE")
    prev.add_argument("--scene", metavar="NAME")
    prev.add_argument("--clamp", action="store_true")
    prev.add_argument("--watch", action="store_true", help="recompile on save, keeping camera and frame")
    from marionette_lang.commands.calibrate import add_parser as calibrate_parser
    from marionette_lang.commands.record import add_parser as record_parser
    from marionette_lang.commands.solve import add_parser as solve_parser
    from marionette_lang.tracking.simulator.simulate import add_parser as simulate_parser

    simulate_parser(sub)
    record_parser(sub)
    calibrate_parser(sub)
    solve_parser(sub)
    _fmt_parser(sub)
    from marionette_lang.diff.cli import add_parser as diff_parser  # light: the engine is imported by its run

    diff_parser(sub)
    from marionette_lang.scaffold import add_parser as new_parser

    new_parser(sub)
    lsp = sub.add_parser("lsp", help="a language server on stdin and stdout, for editors (docs/editors.md)")
    lsp.add_argument("--allow-outside-root", action="store_true",
                     help="let `use` reach files outside the project root (docs/modules.md)")
    for p in (check, comp, rend, prev, *_interchange(sub)):
        p.add_argument("--memory-budget", type=byte_count, metavar="BYTES", default=None,
                       help=f"largest runtime memory a scene may need (default {memory_budget_from_env()})")
        p.add_argument("--max-points", type=byte_count, metavar="N", default=None,
                       help=f"largest cloud a figure may have (default {max_points_from_env()})")
        p.add_argument("--allow-outside-root", action="store_true",
                       help="let `use` reach files outside the project root (docs/modules.md)")
    return parser


def _check(args: argparse.Namespace) -> int:
    status = OK
    for path in args.files:
        diags = Diagnostics()
        program = compile_path(path, diags, clamp=args.clamp, memory_budget=args.memory_budget,
                               max_points=args.max_points, allow_outside_root=args.allow_outside_root,
                               recordings=RECORDINGS)
        diags.print()
        if program is None:
            status = INPUT_ERROR
    return status


def _output_path(args: argparse.Namespace, diags: Diagnostics) -> Path | None:
    from marionette_lang.usd.writer import FORMATS

    out: Path = args.output if args.output is not None else args.file.with_suffix(".usda")
    if out.suffix.lower() not in FORMATS:
        diags.error("E060", f"cannot write `{out}`: unsupported extension `{out.suffix or '(none)'}`", None,
                    "write .usda (text), .usdc or .usd (binary crate)")
        return None
    if out.is_dir():
        diags.error("E061", f"cannot write `{out}`: it is a folder", None, "name a .usda, .usdc or .usd file")
        return None
    return out if writable_folder(out, str(out), diags) else None


def load_scene(args: argparse.Namespace, diags: Diagnostics) -> Scene | None:
    """Compile `args.file` and pick its scene (`--scene`, or the file's only one); None on errors.

    Shared by compile, render and preview; the caller prints `diags`.
    """
    loaded = load_program(args, diags)
    return None if loaded is None else loaded[1]


def load_program(args: argparse.Namespace, diags: Diagnostics) -> tuple[Program, Scene] | None:
    """`load_scene`, with the program it came from (its trackers, for `simulate --tracker`)."""
    return compiler.load_program(args.file, diags, scene=args.scene, clamp=args.clamp,
                                 memory_budget=args.memory_budget, max_points=args.max_points,
                                 allow_outside_root=getattr(args, "allow_outside_root", False), recordings=RECORDINGS)


def _compile(args: argparse.Namespace) -> int:
    diags = Diagnostics()
    out = _output_path(args, diags)
    if out is None:
        diags.print()
        return INPUT_ERROR
    scene = load_scene(args, diags)
    if scene is not None and args.bake:
        from marionette_lang.usd.geometry import bake_fits

        scene = scene if bake_fits(scene, args.memory_budget, diags) else None
    diags.print()
    if scene is None:
        return INPUT_ERROR
    from marionette_lang.usd.writer import write_scene

    try:
        write_scene(scene, out, bake=args.bake)
    except OSError as exc:
        print(f"error[E061]: cannot write `{out}`: {exc.strerror or exc}", file=sys.stderr)
        return INPUT_ERROR
    print(f"wrote {out} (scene {scene.name}: {scene.frame_count} frame{'s' * (scene.frame_count != 1)}, "
          f"{len(scene.figures)} figure{'s' * (len(scene.figures) != 1)})", file=sys.stderr)
    return OK


def _render(args: argparse.Namespace) -> int:
    from marionette_lang.preview.render import run

    return run(args)


def _preview(args: argparse.Namespace) -> int:
    from marionette_lang.preview.window import run

    return run(args)


def _import(args: argparse.Namespace) -> int:
    if args.format == "bvh":
        from marionette_lang.interchange.bvh_import import run
    else:
        from marionette_lang.interchange.c3d_import import run
    return run(args)


def _export(args: argparse.Namespace) -> int:
    from marionette_lang.interchange.bvh_export import run

    return run(args)


def _simulate(args: argparse.Namespace) -> int:
    from marionette_lang.tracking.simulator.simulate import run_simulate

    return run_simulate(args)


def _calibrate(args: argparse.Namespace) -> int:
    from marionette_lang.commands.calibrate import run_calibrate

    return run_calibrate(args)


def _solve(args: argparse.Namespace) -> int:
    from marionette_lang.commands.solve import run_solve

    return run_solve(args)


def _record(args: argparse.Namespace) -> int:
    from marionette_lang.commands.record import run_record

    return run_record(args)


def _fmt(args: argparse.Namespace) -> int:
    from marionette_lang.format.command import run

    return run(args)


def _lsp(args: argparse.Namespace) -> int:
    from marionette_lang.lsp import serve

    return serve(args.allow_outside_root)


def _diff(args: argparse.Namespace) -> int:
    from marionette_lang.diff.cli import run

    return run(args)


def _new(args: argparse.Namespace) -> int:
    from marionette_lang.scaffold import run

    return run(args)


COMMANDS = {"check": _check, "compile": _compile, "render": _render, "preview": _preview, "import": _import,
            "export": _export, "simulate": _simulate, "record": _record,
            "calibrate": _calibrate, "solve": _solve, "fmt": _fmt, "lsp": _lsp, "diff": _diff,
            "new": _new}


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith("-") and argv[0] not in COMMANDS:
        hint = did_you_mean(argv[0], COMMANDS)
        print(f"marionette: error: unknown command `{argv[0]}`" + (f"; {hint}" if hint else ""), file=sys.stderr)
        print("commands: " + ", ".join(COMMANDS), file=sys.stderr)
        return USAGE
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt:
        return 130
    except Exception:
        print("marionette: internal error (this is a bug in marionette_lang; please report it with the "
              "input that caused it):", file=sys.stderr)
        traceback.print_exc()
        return INTERNAL
