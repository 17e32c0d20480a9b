"""One version compiled: its Program, plus the poses and scripts it folds away, by name.

The compile checks everything, but poses and scripts reach its Program only as unnamed
key values inside the clips of scenes that play them, so a pose no scene plays, or which
pose a key names, would be invisible. Once the compile has accepted the file, its own
stages (`Compilation`) resolve every pose and script declaration on its own class.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from marionette_lang.compiler import Compilation, compile_file
from marionette_lang.compiler.syntax import subtrees, tokens
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Program, RecordingProcessor, Vec3

Axis = tuple[str, int]  # (segment name, axis index)
Point = tuple[float, float, str]  # a track point: frame, radians, ease


@dataclass(frozen=True)
class PoseSnap:
    target: str
    values: dict[Axis, float]  # every segment axis of the target class, resolved
    named: frozenset[Axis]  # the axes the pose or its bases set; the others follow the class's rest
    root_at: Vec3 | None  # `root at` when the pose sets it
    base: str | None = None  # `pose NAME : BASE`
    own: frozenset[Axis] = frozenset()  # the axes the pose sets itself, not through its base


@dataclass(frozen=True)
class KeySnap:
    pose: str
    frame: int
    ease: str


@dataclass(frozen=True)
class ScriptSnap:
    target: str
    fps: float | None  # None: the scene's
    interpolate: str
    keys: tuple[KeySnap, ...]
    tracks: dict[Axis, tuple[Point, ...]]


@dataclass(frozen=True)
class Snapshot:
    program: Program
    poses: dict[str, PoseSnap]
    scripts: dict[str, ScriptSnap]


EMPTY = Snapshot(Program((), (), ()), {}, {})  # a file that does not exist on one side (git's /dev/null)


def from_library(path: str) -> bool:
    """Whether a declaration comes from the installed standard library: the same file on both
    sides, so it is never a change, and an added or removed `use std.NAME` is not a list of them."""
    from marionette_lang.compiler.source import STD_DIR

    return Path(path).resolve().is_relative_to(STD_DIR)


def snapshot(path: Path, diags: Diagnostics, clamp: bool = False, allow_outside_root: bool = False, *,
             recordings: Mapping[str, RecordingProcessor] | None = None) -> Snapshot | None:
    """The compiled version at `path`; None (with `diags` filled) when it has errors.

    `allow_outside_root` lets `use` reach files outside the project root, as `--allow-outside-root` does;
    `recordings` are the processors for recorded takes, as the compiler takes them (the command layer's)."""
    compiled = compile_file(path, diags, clamp=clamp, allow_outside_root=allow_outside_root, recordings=recordings)
    if compiled.program is None:
        return None
    # The stages report into `diags` again, but nothing new: they cache what they resolved, and a
    # script's clip at the default rate is the one the compile checked, so its reports are repeats.
    return Snapshot(compiled.program, _poses(compiled), _scripts(compiled))


def _poses(compiled: Compilation) -> dict[str, PoseSnap]:
    """Every pose resolved on the class it is for."""
    table, bodies, poses = compiled.table, compiled.bodies, compiled.poses
    out: dict[str, PoseSnap] = {}
    for name in (n for n, d in table.pose.items() if not from_library(d.path)):
        decl = poses.decl(name)
        body = bodies.get(decl.target) if decl is not None and decl.target is not None else None
        values = poses.values(name, body) if decl is not None and body is not None else None
        if decl is None or body is None or values is None:
            continue
        chain = decl.chain
        named = frozenset((e.segment, int(a)) for entries in chain for e in entries for a in e.angles[0::3])
        own = frozenset((e.segment, int(a)) for e in chain[-1] for a in e.angles[0::3]) if chain else named
        root_at = values.root_at if any(e.at is not None for entries in chain for e in entries) else None
        base = next((str(tokens(t)[0]) for t in subtrees(table.pose[name].tree) if t.data == "base"), None)
        angles = {(s.name, a): values.angles[i][a] for i, s in enumerate(body.segments) for a in range(3)}
        out[name] = PoseSnap(body.name, angles, named, root_at, base, own)
    return out


def _scripts(compiled: Compilation) -> dict[str, ScriptSnap]:
    """Every script resolved on its own class, at the default rate (its own fps is kept apart)."""
    from marionette_lang.compiler.scripts import DEFAULT_FPS

    bodies, scripts = compiled.bodies, compiled.scripts
    out: dict[str, ScriptSnap] = {}
    for name, decl in compiled.table.script.items():
        if from_library(decl.path):
            continue
        target = scripts.target(decl)
        body = bodies.get(target) if target is not None else None
        clip = scripts.clip(decl, body, 0, DEFAULT_FPS, decl.span) if body is not None else None
        if target is None or body is None or clip is None:
            continue
        poses_named = [str(k.children[0]) for k in subtrees(decl.tree) if k.data == "key"]
        eases = clip.eases or ("linear",) * len(clip.key_frames)
        keys = tuple(KeySnap(p, f, e) for p, f, e in zip(poses_named, clip.key_frames, eases, strict=True))
        tracks = {(body.segments[t.segment].name, t.axis): tuple(zip(t.frames, t.values, t.eases, strict=True))
                  for t in clip.tracks}
        out[name] = ScriptSnap(target, compiled.scenes.script_fps(decl), clip.interpolate, keys, tracks)
    return out
