"""The `marionette` command (SPEC section 7).

Exit status: 0 success, 1 the input has errors, 2 wrong usage, 3 internal error.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from marionette_lang import __version__
from marionette_lang.compiler import compile_path, memory_budget_from_env
from marionette_lang.compiler.diagnostics import Diagnostics
from marionette_lang.compiler.names import did_you_mean

OK, INPUT_ERROR, USAGE, INTERNAL = 0, 1, 2, 3


class Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 on usage errors, as SPEC wants
        self.print_usage(sys.stderr)
        self.exit(USAGE, f"marionette: error: {message}\n")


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
    for p in (check, comp):
        p.add_argument("--memory-budget", type=int, metavar="BYTES", default=None,
                       help=f"largest runtime memory a scene may need (default {memory_budget_from_env()})")
    return parser


def _check(args: argparse.Namespace) -> int:
    status = OK
    for path in args.files:
        diags = Diagnostics()
        program = compile_path(path, diags, clamp=args.clamp, memory_budget=args.memory_budget)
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
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        diags.error("E061", f"cannot write `{out}`: folder `{folder}` does not exist", None,
                    "create the folder first")
        return None
    return out


def _compile(args: argparse.Namespace) -> int:
    diags = Diagnostics()
    out = _output_path(args, diags)
    if out is None:
        diags.print()
        return INPUT_ERROR
    program = compile_path(args.file, diags, clamp=args.clamp, scene=args.scene, memory_budget=args.memory_budget)
    if program is None:
        diags.print()
        return INPUT_ERROR
    if args.scene is None:
        if len(program.root_scenes) != 1:
            names = ", ".join(program.root_scenes)
            diags.error("E050", f"`{args.file}` has {len(program.root_scenes)} scenes; pick one with --scene NAME"
                        if program.root_scenes else f"`{args.file}` has no scene to compile", None,
                        f"scenes: {names}" if names else "add a `scene NAME { ... }` block")
            diags.print()
            return INPUT_ERROR
        scene = program.scene(program.root_scenes[0])
    else:
        scene = program.scene(args.scene)
    diags.print()
    from marionette_lang.usd.writer import write_scene

    try:
        write_scene(scene, out)
    except OSError as exc:
        print(f"error[E061]: cannot write `{out}`: {exc.strerror or exc}", file=sys.stderr)
        return INPUT_ERROR
    print(f"wrote {out} (scene {scene.name}: {scene.frame_count} frames, "
          f"{len(scene.figures)} figure{'s' * (len(scene.figures) != 1)})", file=sys.stderr)
    return OK


COMMANDS = {"check": _check, "compile": _compile}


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
