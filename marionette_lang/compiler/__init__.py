"""The compiler: source files in, checked IR out, every diagnostic collected.

Stages (each its own module): source (loading and `use`), declarations (symbol
table), bodies, poses, scripts, scenes. `compile_file` runs them all, with the budgets
(`budget`: memory, points) applied by the scenes stage from declared sizes before any frame
is sampled or allocated at runtime, and hands back every stage's
result as one `Compilation`, so a tool that needs more than the Program (diff, the
language server) reads it there instead of running the stages again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from marionette_lang.core.diagnostics import Diagnostic, Diagnostics
from marionette_lang.core.names import did_you_mean

if TYPE_CHECKING:  # the stages and the IR (numpy) are imported when a compile runs: importing the
    # package to reach one module (`source` alone, as fmt does) stays light
    from marionette_lang.compiler.bodies import Bodies
    from marionette_lang.compiler.declarations import Table
    from marionette_lang.compiler.poses import Poses
    from marionette_lang.compiler.scenes import Scenes
    from marionette_lang.compiler.scripts import Scripts
    from marionette_lang.compiler.source import Loaded
    from marionette_lang.core.ir import Program, RecordingProcessor, Scene

# A file not UTF-8 or with a syntax error, unreadable, an unknown module, a `use` leaving the project root.
LOAD_FAILURES = {"E001", "E010", "E012", "E130", "E131", "E132"}

@dataclass(frozen=True)
class Compilation:
    """Every stage's result of one compile. The stages resolve on demand and cache what they
    resolved, so asking them again (a pose on its class, a script at the default rate) costs
    little; what they report then goes to the bag the compile was given."""

    loaded: Loaded  # the files, dependencies before dependants, and their `use` edges
    table: Table  # the symbol table
    bodies: Bodies
    poses: Poses
    scripts: Scripts
    scenes: Scenes
    program: Program | None  # None when there are errors


def compile_file(path: str | Path, diags: Diagnostics, *, clamp: bool = False, scene: str | None = None,
                 memory_budget: int | None = None, max_points: int | None = None,
                 allow_outside_root: bool = False,
                 recordings: Mapping[str, RecordingProcessor] | None = None, scenes: bool = True) -> Compilation:
    """Compile a file and keep every stage's result; `scene` restricts scene checks to one scene,
    and `scenes=False` skips them all (what `solve` needs is a tracker and its class: a scene that
    plays the very take it is about to write must not stop it).

    `allow_outside_root` lets `use` reach files outside the project root (docs/modules.md).
    `recordings` maps a recording's file suffix (`.mtake`) to what turns it into angles for
    `take ... via TRACKER`: the command layer passes tracking's, so the compiler never imports it.
    The cyclic garbage collector is paused meanwhile (`collector`: the front end makes no cycles)."""
    from marionette_lang.compiler.collector import paused

    with paused():
        return _compile(Path(path), diags, clamp, scene, memory_budget, max_points, allow_outside_root,
                        recordings or {}, scenes)


def compile_path(path: str | Path, diags: Diagnostics, *, clamp: bool = False, scene: str | None = None,
                 memory_budget: int | None = None, max_points: int | None = None,
                 allow_outside_root: bool = False,
                 recordings: Mapping[str, RecordingProcessor] | None = None, scenes: bool = True) -> Program | None:
    """`compile_file`'s Program alone: None when there are errors.

    The stages' trees are let go inside the paused block: resuming the collector with them still
    alive would have its first collection walk them all (a tenth of the front end's time)."""
    from marionette_lang.compiler.collector import paused

    with paused():
        return compile_file(path, diags, clamp=clamp, scene=scene, memory_budget=memory_budget,
                            max_points=max_points, allow_outside_root=allow_outside_root,
                            recordings=recordings, scenes=scenes).program


def load_program(path: Path, diags: Diagnostics, *, scene: str | None = None, clamp: bool = False,
                 memory_budget: int | None = None, max_points: int | None = None, allow_outside_root: bool = False,
                 recordings: Mapping[str, RecordingProcessor] | None = None) -> tuple[Program, Scene] | None:
    """Compile `path` and pick its scene (`scene`, or the file's only one), with the program it came
    from; None on errors. What compile, render, preview, export and simulate start from; the
    caller prints `diags`."""
    program = compile_path(path, diags, clamp=clamp, scene=scene, memory_budget=memory_budget,
                           max_points=max_points, allow_outside_root=allow_outside_root, recordings=recordings)
    if program is None:
        return None
    if scene is not None:
        return program, program.scene(scene)
    if len(program.root_scenes) != 1:
        names = ", ".join(program.root_scenes)
        diags.error("E050", f"`{path}` has {len(program.root_scenes)} scenes; pick one with --scene NAME"
                    if program.root_scenes else f"`{path}` has no scene to compile", None,
                    f"scenes: {names}" if names else "add a `scene NAME { ... }` block")
        return None
    return program, program.scene(program.root_scenes[0])


def _compile(path: Path, diags: Diagnostics, clamp: bool, scene: str | None, memory_budget: int | None,
             max_points: int | None, allow_outside_root: bool,
             recordings: Mapping[str, RecordingProcessor], with_scenes: bool = True) -> Compilation:
    # The stages are imported here, not at the top, so that importing the package to reach
    # one module (`source` alone, as fmt does) does not load numpy and the runtime with the stages.
    from marionette_lang.compiler.bodies import Bodies
    from marionette_lang.compiler.budget import memory_budget_from_env
    from marionette_lang.compiler.declarations import collect
    from marionette_lang.compiler.poses import Poses
    from marionette_lang.compiler.scenes import Scenes
    from marionette_lang.compiler.source import display, load
    from marionette_lang.compiler.trackers import Trackers
    from marionette_lang.core.ir import Program

    budget = memory_budget if memory_budget is not None else memory_budget_from_env()
    files = load(Path(path), diags, allow_outside_root)
    loaded = len(diags.items)
    # A file that could not be read or parsed declares nothing, so names it would have declared
    # are unknown everywhere: those follow-on errors are noise and are dropped below.
    lost = any(d.code in LOAD_FAILURES for d in diags.errors)
    table = collect(files, diags)
    bodies = Bodies(table, diags)
    poses = Poses(table, bodies, diags, clamp)
    scenes = Scenes(table, bodies, poses, diags, max_points, clamp, recordings, memory_budget=budget)
    all_bodies = bodies.all()
    for name in table.pose:
        decl = poses.decl(name)
        if decl is not None and decl.target is not None and (body := bodies.get(decl.target)) is not None:
            poses.values(name, body)
    for script in table.script.values():
        scenes.check_script(script)
    checker = Trackers(bodies, diags)
    trackers = [t for t in (checker.tracker(d, table.body) for d in table.tracker.values()) if t is not None]
    root = display(files.entry)  # resolved by load, which also survives a link loop
    root_scenes = tuple(table.scene_order.get(root, ())) or tuple(table.scene)
    wanted = list(table.scene) if with_scenes else []
    if scene is not None:
        if scene not in table.scene:
            diags.error("E050", f"unknown scene `{scene}`", None,
                        did_you_mean(scene, table.scene) or
                        ("scenes in this file: " + ", ".join(root_scenes) if root_scenes else "this file has no scene"))
            wanted = []
        else:
            wanted = [scene]
    out: list[Scene] = []
    for name in wanted:
        compiled = scenes.scene(table.scene[name])  # over a budget: None, refused before the work
        if compiled is not None:
            out.append(compiled)
    table.drop_repeats(diags)
    if lost:
        diags.keep(_not_follow_on, loaded)
    program = None if diags.has_errors else Program(tuple(out), tuple(all_bodies), root_scenes, tuple(trackers))
    return Compilation(files, table, bodies, poses, scenes.scripts, scenes, program)


def _not_follow_on(d: Diagnostic) -> bool:
    """After a file failed to load: an `unknown` name or a module it would have provided is noise."""
    return not (d.code == "E136" or (d.code in ("E030", "E050") and d.message.startswith("unknown ")))
