"""The `marionette` command (SPEC section 7): the list of subcommands, and running the one asked for.

Each subcommand is a module of `marionette_lang.commands` of one shape (`NAME`, `HELP`,
`arguments(parser)`, `run(args)`; see that package). They are listed here by name, module and help
line, and only the module of the command asked for is imported: `marionette check` does not pay
for the formatter, the diff engine or the tracking commands, and `marionette --help` builds its
list from the lines below without importing any.

Exit status (`core.exits.Exit`): 0 success, 1 the input has errors, 2 wrong usage, 3 internal
error, 130 interrupted (SIGINT), 143 terminated (SIGTERM).

SIGTERM takes Ctrl-C's path: while a command runs, it raises `Terminated`, a KeyboardInterrupt, where
the program is, so every `finally` that removes a temporary file on Ctrl-C runs for it too, and the
run exits 143, the status a shell shows for a process SIGTERM ended (docs/cli.md, "Outputs").
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import signal
import sys
import threading
import traceback
from collections.abc import Iterable, Iterator, Sequence
from types import ModuleType
from typing import NamedTuple

from marionette_lang import __version__
from marionette_lang.commands.options import Parser
from marionette_lang.core.exits import Exit
from marionette_lang.core.names import did_you_mean


class Command(NamedTuple):
    name: str
    module: str  # in marionette_lang.commands
    help: str  # the module's HELP, here so `marionette --help` imports no command (a test checks they agree)


# In the order `marionette --help` lists them.
COMMANDS = {c.name: c for c in (
    Command("check", "check", "parse and validate, print diagnostics"),
    Command("compile", "compile_", "write USD (.usda, .usdc, .usd)"),
    Command("render", "render", "offscreen frames through OpenImageIO"),
    Command("preview", "preview", "interactive PyVista window with a timeline"),
    Command("plot", "plot", "a figure's joint angle curves over a scene's frames, as PNG or SVG"),
    Command("simulate", "simulate", "film a figure with the virtual rig and send the tracker protocol"),
    Command("record", "record", "record the tracker's stream from a serial port to a .mtake take"),
    Command("calibrate", "calibrate", "a recorded pass of the calibration grid to rig.json"),
    Command("solve", "solve", "a recorded .mtake, or a lab's .c3d/.trc markers, through a tracker to an angles take"),
    Command("calibrate-subject", "calibrate_subject",
            "fit a subject's segment lengths and marker offsets to a lab's trial, written as a species"),
    Command("fmt", "fmt", "canonical formatting, comments kept"),
    Command("diff", "diff", "a semantic diff of two versions (files or REV:path from git)"),
    Command("new", "new", "create a project scaffold in ./NAME (docs/new.md)"),
    Command("lsp", "lsp", "a language server on stdin and stdout, for editors (docs/editors.md)"),
    Command("import", "import_", "BVH or USD skeleton to a class and take, or onto a declared one; C3D/TRC to a take"),
    Command("export", "export", "a compiled figure's motion as BVH"),
)}
# The order an unknown command's message lists them in, kept as it was.
LISTED = ("check", "compile", "render", "preview", "import", "export", "simulate", "record", "calibrate", "solve",
          "fmt", "lsp", "diff", "new")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as Ctrl-C's KeyboardInterrupt is, so that the same cleanup runs for both."""


def _terminate(signum: int, frame: object) -> None:
    raise Terminated


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises `Terminated` meanwhile. Signals reach only the main thread, so elsewhere (a
    caller's worker thread) this does nothing; the handler before is put back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


def command_module(name: str) -> ModuleType:
    """The module of command `name` (imported now, if it was not)."""
    return importlib.import_module(f"marionette_lang.commands.{COMMANDS[name].module}")


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The `marionette` parser, with every command's arguments, or only those of `commands` (the
    others are listed with their help line but take no arguments, and their modules are not imported)."""
    wanted = set(COMMANDS if commands is None else commands)
    parser = Parser(prog="marionette", description="Compile marionette scene files to animated USD.")
    parser.add_argument("--version", action="version", version=f"marionette {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS.values():
        p = sub.add_parser(command.name, help=command.help)
        if command.name in wanted:
            command_module(command.name).arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and not argv[0].startswith("-") and argv[0] not in COMMANDS:
        hint = did_you_mean(argv[0], COMMANDS)
        print(f"marionette: error: unknown command `{argv[0]}`" + (f"; {hint}" if hint else ""), file=sys.stderr)
        print("commands: " + ", ".join(LISTED), file=sys.stderr)
        return Exit.USAGE
    # argparse hands the rest to the sub-parser of the first word that is not an option (the top
    # level's options take no values): the first command name, if any, is the one to build.
    chosen = next((arg for arg in argv if arg in COMMANDS), None)
    parser = build_parser(() if chosen is None else (chosen,))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        with sigterm_as_interrupt():
            return int(command_module(args.command).run(args))
    except Terminated:
        return Exit.TERMINATED
    except KeyboardInterrupt:
        return Exit.INTERRUPTED
    except Exception:
        print("marionette: internal error (this is a bug in marionette_lang; please report it with the "
              "input that caused it):", file=sys.stderr)
        traceback.print_exc()
        return Exit.INTERNAL
