"""`marionette import bvh FILE --onto CLASS`: a BVH's motion retargeted onto a declared class.

`--onto` names where the class is and, after a colon, which one: `std.human`, `std.human:female_50`,
`figures.mar`, `figures.mar:robot` (without a name: the one class that file declares). `--species S`
picks a species of it. OUT.mar holds a scene that `use`s that file and plays OUT.npz, an angles take
typed to the class (docs/interchange.md, "Retargeting"). Problems with `--onto` are E112, with the
map E111; the BVH's own are as for a plain import.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.exits import Exit
from marionette_lang.core.ir import Body, Segment
from marionette_lang.core.names import did_you_mean
from marionette_lang.core.outputs import write_text_atomic
from marionette_lang.core.take import Take, save_take
from marionette_lang.interchange.bvh import BvhError, parse_bvh
from marionette_lang.interchange.bvh_import import (
    DEG,
    UNITS,
    Imported,
    Source,
    bvh_source,
    convert_source,
    fps_text,
    identifier,
    mar_output,
    read_input,
    report,
    scene_lines,
)
from marionette_lang.interchange.retarget import Link, retarget
from marionette_lang.interchange.retarget_maps import BUILT_IN, BoneMap, bare
from marionette_lang.interchange.retarget_toml import MapError, read_map, value_span

NOWHERE = Span("", 1, 1, 1, 1)


@dataclass(frozen=True)
class Target:
    body: Body  # what the figure is: the class, or the species asked for
    use: str  # the `use` line that brings it into OUT.mar


def find_target(onto: str, species: str | None, out: Path, diags: Diagnostics) -> Target | None:
    """The class or species `--onto` (and `--species`) name, compiled; None after E112 or the file's errors."""
    from marionette_lang.compiler import compile_path
    from marionette_lang.compiler.paths import STD_DIR, display
    from marionette_lang.compiler.source import std_modules

    where, _, name = onto.rpartition(":") if ":" in onto and not os.path.exists(onto) else (onto, "", "")
    if where.startswith("std."):
        if where[4:] not in std_modules():
            diags.error("E112", f"--onto `{where}` is not a library module", None,
                        did_you_mean(where, [f"std.{m}" for m in std_modules()]) or
                        "library modules: " + ", ".join(f"std.{m}" for m in std_modules()))
            return None
        path, use = STD_DIR / f"{where[4:]}.mar", f"use {where}"
    else:
        path = Path(where)
        if path.suffix != ".mar" or not path.is_file():
            diags.error("E112", f"--onto `{where}` is neither `std.MODULE` nor a .mar file", None,
                        "name a library module (std.human) or the file declaring the class, then `:NAME`")
            return None
        rel = Path(os.path.relpath(path.resolve(), out.parent.resolve())).as_posix()
        use = f'use "{rel}"'
    program = compile_path(path, diags, scenes=False)
    if program is None:
        return None
    bodies = {b.name: b for b in program.bodies}
    if not name:
        own = [b.name for b in program.bodies if b.kind == "class" and b.span.path == display(path)]
        if len(own) != 1:
            diags.error("E112", f"`{where}` declares {len(own)} classes: say which with `--onto {where}:NAME`", None,
                        "classes: " + ", ".join(own) if own else "declare a class there")
            return None
        name = own[0]
    if name not in bodies:
        diags.error("E112", f"`{where}` has no class or species `{name}`", None,
                    did_you_mean(name, bodies) or "declared: " + ", ".join(bodies))
        return None
    body = bodies[name]
    if species is not None:
        kin = [b.name for b in program.bodies if b.kind == "species" and body.name in b.lineage]
        if species not in kin or body.kind == "species":
            diags.error("E112", f"`{species}` is not a species of {body.name}", None,
                        did_you_mean(species, kin) or ("species of it: " + ", ".join(kin) if kin else
                                                       f"{body.name} has no species"))
            return None
        body = bodies[species]
    return Target(body, use)


def open_ranges(body: Body) -> tuple[tuple[tuple[float, float] | None, ...], ...]:
    """The class's limits with every range opened and every fixed axis kept: what `--ignore-limits` fits."""
    return tuple(tuple(r if r is None or r[0] == r[1] else None for r in s.limits) for s in body.segments)


def source_body(imp: Imported) -> Body:
    """The BVH's own class as a Body, for forward kinematics of its joints."""
    segs = tuple(Segment(s.name, s.parent, s.length, 0.0, tuple(float(a) * DEG for a in s.rest),  # type: ignore[arg-type]
                         (None, None, None), None, NOWHERE) for s in imp.segments)
    at = imp.take.root_at[0] if imp.take.root_at is not None else np.zeros(3)
    return Body(imp.name, "class", imp.name, (imp.name,), segs, (float(at[0]), float(at[1]), float(at[2])), None,
                NOWHERE)


Found = tuple[tuple[Link, ...], int]  # the resolved bones and the source segment carrying the root


def links_for(bone_map: BoneMap, src: Source, imp: Imported, body: Body, diags: Diagnostics) -> Found | None:
    """The map's bones resolved against the source's joints (a BVH's, a USD skeleton's) and the class's
    segments; None after E111."""
    loose = not bone_map.path  # built-in maps ignore a joint name's namespace (`mixamorig:`)
    seg_of = {s.joint: i for i, s in enumerate(imp.segments) if s.joint}
    by_name = {(bare(j) if loose else j): n for n, j in enumerate(src.names)}
    names = [s.name for s in imp.segments]
    text = diags.sources.get(bone_map.path, "")

    def fail(message: str, span: Span | None, hint: str | None) -> None:
        diags.error("E111", message + ("" if span else f" (map {bone_map.name})"), span, hint)

    def joint_point(n: int, end: bool) -> tuple[int, bool]:
        seg = seg_of[src.names[n]]
        link = f"{names[seg]}_to_end"
        return (names.index(link), True) if end and link in names else (seg, end)

    def lookup(options: tuple[str, ...], span: Span | None) -> tuple[int, bool, int] | None:
        for option in options:
            if option in by_name:
                return (*joint_point(by_name[option], False), by_name[option])
            base = option.removesuffix(".end")
            if base != option and base in by_name and src.ends[by_name[base]] is not None:
                return (*joint_point(by_name[base], True), by_name[base])
        shown = options[0]
        fail(f"`{shown}` is not a joint of `{Path(src.path).name}`",
             value_span(span, text, shown) if span else None,
             did_you_mean(shown.removesuffix(".end"), by_name) or "joints: " + ", ".join(list(by_name)[:12]))
        return None

    links = []
    for bone in bone_map.bones:
        if bone.segment not in body.names:
            fail(f"`{bone.segment}` is not a segment of {body.name}", bone.span,
                 did_you_mean(bone.segment, body.names) or "segments: " + ", ".join(body.names[1:]))
            return None
        target = body.index(bone.segment)
        if body.segments[target].length <= 0:
            fail(f"`{bone.segment}` has length 0: it has no direction to follow", bone.span,
                 "map segments that have a length")
            return None
        start = lookup(bone.start, bone.span)
        if start is None:
            return None
        if bone.end:
            end = lookup(bone.end, bone.span)
            if end is None:
                return None
        else:  # one name: the bone to that joint's only child joint or End Site
            joint, has_end = src.names[start[2]], src.ends[start[2]] is not None
            kids = [n for n, parent in enumerate(src.parents) if parent == start[2]]
            if len(kids) + has_end != 1:
                fail(f"`{joint}` has {len(kids) + has_end} children: say where its bone ends",
                     value_span(bone.span, text, bone.start[0]) if bone.span else None,
                     f'{bone.segment} = ["{joint}", "CHILD"] (or "{joint}.end" for its End Site)')
                return None
            end = (*joint_point(kids[0], False), kids[0]) if kids else (*joint_point(start[2], True), start[2])
        links.append(Link(target, start[:2], end[:2], start[0]))
    if not links:
        fail("the map names no bones", None, "add a `[bones]` table")
        return None
    root = lookup(bone_map.root or (src.names[0],), bone_map.root_span)
    return None if root is None else (tuple(links), root[0])


def choose_map(given: str | None, src: Source, imp: Imported, body: Body,
               diags: Diagnostics) -> tuple[BoneMap, Found] | None:
    """`--map` (a built-in's name or a TOML file), or the first built-in map that fits the file."""
    if given is not None:
        try:
            bone_map = BUILT_IN[given] if given in BUILT_IN else read_map(Path(given), diags)
        except MapError:
            return None
        found = links_for(bone_map, src, imp, body, diags)
        return None if found is None else (bone_map, found)
    for bone_map in BUILT_IN.values():
        found = links_for(bone_map, src, imp, body, Diagnostics())
        if found is not None:
            return bone_map, found
    diags.error("E111", f"no built-in map fits `{Path(src.path).name}` onto {body.name}", None,
                f"give --map MAP.toml naming the {src.kind} joint each segment follows (docs/interchange.md, "
                "Retargeting); "
                "built-in maps: " + ", ".join(BUILT_IN))
    return None


def import_onto(src: Path, output: Path | None, onto: str, *, species: str | None = None, map_file: str | None = None,
                length_unit: str = "cm", up: str = "y", scale: float = 1.0, ignore_limits: bool = False) -> int:
    """`import bvh FILE --onto ...`: write OUT.mar and the retargeted take OUT.npz; 0 written, 1 bad input.
    With `ignore_limits` the fit follows the bones past the class's ranges (fixed axes kept)."""
    diags = Diagnostics()
    out = mar_output(output, src, diags)
    target = find_target(onto, species, out, diags) if out is not None else None
    data = read_input(src, diags) if target is not None else None
    if out is None or target is None or data is None:
        diags.print()
        return Exit.INPUT_ERROR
    name = identifier(out.stem, "figure")
    try:
        source = bvh_source(parse_bvh(data, str(src)))
        imp = convert_source(source, name, UNITS[length_unit] * scale, up)
    except BvhError as exc:
        report(diags, exc, data)
        diags.print()
        return Exit.INPUT_ERROR
    meta = {"bvh_up": up, "bvh_metres_per_unit": repr(UNITS[length_unit] * scale)}
    return write_onto(source, imp, target, out, map_file=map_file, ignore_limits=ignore_limits, meta=meta,
                      diags=diags)


def write_onto(source: Source, imp: Imported, target: Target, out: Path, *, map_file: str | None,
               ignore_limits: bool, meta: dict[str, str], diags: Diagnostics, scene: tuple[int, int] | None = None,
               start: int = 0) -> int:
    """The retargeting step `import bvh --onto` and `import usd --onto` share: the source's own class and
    take (`imp`) onto `target` by a map; writes OUT.mar (its scene over `scene`, by default the take's
    frames, playing the take from `start`) and OUT.npz, or prints E111 and writes nothing."""
    chosen = choose_map(map_file, source, imp, target.body, diags)
    if chosen is None:
        diags.print()
        return Exit.INPUT_ERROR
    bone_map, (links, root) = chosen
    body, name, kind = target.body, imp.name, source.kind
    assert imp.take.angles is not None and imp.take.root_at is not None
    limits = open_ranges(body) if ignore_limits else None
    done = retarget(source_body(imp), imp.take.angles, imp.take.root_at, body, links, root, imp.take.fps, limits)
    take_path = out.with_name(f"{out.stem}.npz")
    meta = {"retarget_map": bone_map.name, "retarget_scale": repr(done.scale),
            "retarget_limits": "ignored" if ignore_limits else "kept", **meta}
    save_take(take_path, Take("angles", imp.take.fps, body.names, body.class_name, done.angles, done.root_at,
                              source=Path(source.path).name, meta=meta))
    frames, src = imp.take.frame_count, Path(source.path)
    write_text_atomic(out, "\n".join([
        "marionette 1", f"# Retargeted from `{src.name}` onto {body.name} by `marionette import {kind.lower()} --onto` "
        f"(map {bone_map.name}; docs/interchange.md, Retargeting).", target.use, "",
        *scene_lines(name, body.name, imp.take.fps, take_path.name, scene or (0, frames - 1), start)]))
    print(f"wrote {out} and {take_path.name} ({body.name}: {len(links)} segments follow the {kind} by map "
          f"{bone_map.name}, {frames} frame{'s' * (frames != 1)} at {fps_text(imp.take.fps)} fps)")
    worst = max(done.errors, key=done.errors.__getitem__)
    print(f"{src}: retargeted: root travel x {done.scale:.3f}; median direction error {worst} "
          f"{done.errors[worst]:.1f}deg at most ("
          + ", ".join(f"{k} {v:.1f}" for k, v in done.errors.items()) + "); feet in stance: "
          + ", ".join(f"{k} {n} frames within {h * 100:.1f}cm of the ground" for k, (n, h) in done.feet.items()),
          file=sys.stderr)
    return Exit.OK
