"""`marionette import bvh`: a BVH file becomes a class, a take and a `.mar` that plays it.

SPEC section 9 is the contract, docs/interchange.md the choices it leaves open. Each BVH joint
J gets a constant rotation A_J from its BVH frame to its segment frame (+Z along the segment),
so a child C under attach frame P turns by A_P^-1 R_C A_C, which `matrix_euler` decomposes
exactly. The shared conventions (units, up axis, names, outputs) live here and are reused by
`bvh_export` and `c3d_import`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from anyascii import anyascii

from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.exits import Exit
from marionette_lang.core.inputs import InputError, path_problem, read_bounded
from marionette_lang.core.outputs import writable_folder, write_text_atomic
from marionette_lang.core.take import Take, save_take
from marionette_lang.interchange.bvh import Bvh, BvhError, decode, parse_bvh
from marionette_lang.interchange.bvh_tree import Tree, reach, tree
from marionette_lang.runtime.rotations import matrix_euler

UNITS = {"cm": 0.01, "m": 1.0, "mm": 0.001, "in": 0.0254}  # metres per file unit
# World = UP[axis] @ file: with +Y up, (x, y, z) -> (x, -z, y), the standard rotation +90 deg about X.
UP = {"y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), "z": np.eye(3)}
DEG = math.pi / 180.0  # as the compiler converts `deg`, so angles read back from text match exactly


def identifier(raw: str, fallback: str) -> str:
    """SPEC section 9's rule: lowercase, runs outside [a-z0-9] -> `_`; a leading digit gets `_`. Letters
    outside ASCII are transliterated first (`Hüfte` -> `hufte`, `左腕` -> `zuowan`), not lost."""
    name = re.sub(r"[^a-z0-9]+", "_", anyascii(raw).lower()) or fallback
    return f"_{name}" if name[0].isdigit() else name


def unique(names: list[str], taken: set[str]) -> list[str]:
    """The first of each name keeps it; later ones get `_2`, `_3`, ... (skipping names in `taken`)."""
    out: list[str] = []
    for name in names:
        pick, k = name, 2
        while pick in taken:
            pick, k = f"{name}_{k}", k + 1
        taken.add(pick)
        out.append(pick)
    return out


def num(value: float, unit: str = "") -> str:
    """A number as the .mar text writes it: 10 significant digits, never `-0`."""
    text = f"{value:.10g}"
    return ("0" if text in ("-0", "0") else text) + unit


def output_path(given: Path | None, source: Path, suffix: str, diags: Diagnostics) -> Path | None:
    """OUT (default `<stem><suffix>` beside the source), checked before any work (E060, E061)."""
    out = given if given is not None else source.with_suffix(suffix)
    if out.suffix.lower() != suffix:
        diags.error("E060", f"cannot write `{out}`: this command writes a `{suffix}` file", None,
                    f"name the output `{out.with_suffix(suffix).name}`")
        return None
    problem = path_problem(out)
    if problem is not None:  # before the path reaches the system, which raises for it
        diags.error("E061", f"cannot write `{out}`: {problem}", None, f"name a {suffix} file")
        return None
    if out.is_dir():
        diags.error("E061", f"cannot write `{out}`: it is a folder", None, f"name a {suffix} file")
        return None
    return out if writable_folder(out, str(out), diags) else None


def mar_output(given: Path | None, source: Path, diags: Diagnostics) -> Path | None:
    """An importer's OUT.mar (`output_path`), whose stem also names the take the text quotes."""
    out = output_path(given, source, ".mar", diags)
    if out is not None and '"' in out.stem:
        diags.error("E060", f"cannot write `{out}`: the take's name would hold a double quote", None,
                    "pick an output name without `\"`")
        return None
    return out


MAX_BVH_BYTES = 1 << 29  # 512 MB of text: hours of motion capture; a larger file is refused, not parsed


def read_input(path: Path, diags: Diagnostics, limit: int = MAX_BVH_BYTES) -> bytes | None:
    """The file's bytes, or None after E100: a regular file (links followed) of at most `limit` bytes."""
    try:
        return read_bounded(path, limit)
    except InputError as exc:
        diags.error("E100", f"cannot read `{path}`: {exc.reason}", None, "check the path")
        return None


def report(diags: Diagnostics, error: BvhError, data: bytes) -> None:
    if error.diagnostics and error.diagnostics[0].span is not None:
        diags.sources[error.diagnostics[0].span.path] = decode(data)
    for d in error.diagnostics:
        diags.error(d.code, d.message, d.span, d.hint)


def angles_between(before: np.ndarray, turns: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(F, 3) angles of `before @ turns[f] @ after`, continuous over frames."""
    m = np.einsum("jkf,kl->jlf", np.tensordot(before, turns, axes=(1, 0)), after)
    return continuous(matrix_euler(m.transpose(2, 0, 1)))


def continuous(angles: np.ndarray) -> np.ndarray:
    """(F, 3) angles made continuous over frames: np.unwrap's rule, in fewer passes."""
    step = np.diff(angles, axis=0)  # no step beyond half a turn
    angles[1:] = angles[0] + np.cumsum(step - 2 * np.pi * np.round(step / (2 * np.pi)), axis=0)
    return angles


def align(v: np.ndarray) -> np.ndarray:
    """The minimal rotation turning +Z onto the direction of v (a half turn about X for -Z)."""
    u = v / np.linalg.norm(v)
    if u[2] < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.array([[0.0, 0.0, u[0]], [0.0, 0.0, u[1]], [-u[0], -u[1], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + u[2])


@dataclass(frozen=True)
class Seg:
    """One segment of the imported class; `rest` is exactly what the .mar writes."""

    name: str
    parent: int  # index into the segment list; -1 for the root
    length: float  # metres
    rest: tuple[str, str, str]  # degrees as written
    locked: bool  # a fixed link: limits equal to its rest
    joint: str  # the BVH joint it stands for ("" for the root and links)


@dataclass(frozen=True, eq=False)
class Source:
    """A skeleton and its motion as `convert` takes it, from any format: a BVH file (`bvh_source`) or a
    UsdSkel skeleton (`usd_import`). Joints are in file order, parents before children."""

    path: str  # the file read
    kind: str  # what the file is, for messages: "BVH", "USD"
    names: tuple[str, ...]  # each joint's name as the file spells it
    parents: tuple[int, ...]  # each joint's parent, -1 for the root
    ends: tuple[np.ndarray | None, ...]  # each joint's End Site offset (file units), or None
    tree: Tree
    fps: float
    frames: int
    meta: dict[str, str]  # the take's metadata


def bvh_source(bvh: Bvh) -> Source:
    """A parsed BVH as a Source. Raises BvhError (E104) for a joint that moves as a segment cannot."""
    ends = tuple(np.array(j.end_site) if j.end_site is not None else None for j in bvh.joints)
    return Source(bvh.path, "BVH", tuple(j.name for j in bvh.joints), tuple(j.parent for j in bvh.joints), ends,
                  tree(bvh), bvh.fps, len(bvh.motion), {"bvh_frame_time": repr(bvh.frame_time)})


@dataclass(frozen=True, eq=False)
class Imported:
    name: str
    segments: tuple[Seg, ...]
    take: Take
    stature: float


def _deg_text(m: np.ndarray) -> tuple[str, str, str]:
    a = np.degrees(matrix_euler(m))
    return num(float(a[0])), num(float(a[1])), num(float(a[2]))


def convert(bvh: Bvh, name: str, unit: float, up: str) -> Imported:
    """The class and its take of a BVH file; positions are reproduced exactly by SPEC section 5's FK."""
    return convert_source(bvh_source(bvh), name, unit, up)


def convert_source(src: Source, name: str, unit: float, up: str) -> Imported:
    """The class and its take of any skeleton; positions are reproduced exactly by SPEC section 5's FK.
    `unit` is metres per file unit, `up` a key of UP."""
    joints, frames, up_m = src.names, src.frames, UP[up]
    nodes = (t := src.tree).nodes
    kids: list[list[int]] = [[] for _ in nodes]
    for n, node in enumerate(nodes):
        if node.parent >= 0:
            kids[node.parent].append(n)
    # A BVH root named `root` (as `export bvh` writes it) is the figure's root, which has length 0.
    merged = nodes[0].joint == 0 and identifier(joints[0], "joint") == "root"
    length, rot, linked = [0.0] * len(nodes), [np.eye(3)] * len(nodes), [False] * len(nodes)
    for n, node in enumerate(nodes):  # a moving child hangs from the end of its parent, whatever that is
        targets = [nodes[c].offset for c in kids[n] if nodes[c].path is None]
        targets += [node.end] if node.end is not None else []
        if not (n == 0 and merged) and targets and _nonzero(targets[0]) and all(
                np.array_equal(t, targets[0]) for t in targets):
            length[n], rot[n] = float(np.linalg.norm(targets[0])), align(targets[0])
        else:  # children at different offsets (or none): length 0, links to the ones off the joint
            linked[n] = any(_nonzero(t) for t in targets)
    by_joint = unique([identifier(j, "joint") for j in joints[merged:]], {"root"})
    names = [(["root", *by_joint] if merged else by_joint)[node.joint] for node in nodes]
    # Links in the order they are declared: before the child they lead to, or after their joint for an End Site.
    wanted = []
    for n, node in enumerate(nodes):
        if node.path is not None:
            wanted += [f"{names[node.parent]}_to_{names[n]}_1", f"{names[node.parent]}_to_{names[n]}_2"]
        elif node.parent >= 0 and linked[node.parent] and _nonzero(node.offset):
            wanted.append(f"{names[node.parent]}_to_{names[n]}")
        if linked[n] and node.end is not None and _nonzero(node.end):
            wanted.append(f"{names[n]}_to_end")
    link_names = iter(unique(wanted, set(names)))
    segs: list[Seg] = [Seg("root", -1, 0.0, _deg_text(up_m), False, joints[0] if merged else "")]
    series = [_constant(segs[0].rest, frames)]  # per segment: (F, 3) radians
    seg_of = [0] * len(nodes)

    def link(parent: int, offset: np.ndarray) -> np.ndarray:
        a = align(offset)
        segs.append(Seg(next(link_names), parent, float(np.linalg.norm(offset)) * unit, _deg_text(a), True, ""))
        series.append(_constant(segs[-1].rest, frames))
        return a

    def reach_to(parent: int, path: np.ndarray) -> np.ndarray:
        """Two moving links from the end of node `parent` along `path`; their end's rotation (F, 3, 3)."""
        a, first, second = reach(path @ rot[parent] - np.array([0.0, 0.0, length[parent]]))
        for turn, under in ((first, seg_of[parent]), (second, len(segs))):
            segs.append(Seg(next(link_names), under, a * unit, _deg_text(turn[0]), False, ""))
            series.append(continuous(matrix_euler(turn)))
        return np.einsum("fij,fjk->fik", first, second)

    for n, node in enumerate(nodes):
        joint = joints[node.joint]
        if n == 0 and merged:
            series[0] = angles_between(up_m, node.turns, np.eye(3))
        elif node.path is not None:
            bend = reach_to(node.parent, node.path)
            before = np.einsum("fji,kj->fik", bend, rot[node.parent])  # bend^T A_P^T
            seg_of[n] = len(segs)
            segs.append(Seg(names[n], len(segs) - 1, length[n] * unit, _deg_text(before[0] @ rot[n]), False,
                            joint))
            series.append(continuous(matrix_euler(np.einsum("fij,jkf,kl->fil", before, node.turns, rot[n]))))
        else:
            parent_seg, attach = (0, np.eye(3)) if node.parent < 0 else (seg_of[node.parent], rot[node.parent])
            if node.parent >= 0 and linked[node.parent] and _nonzero(node.offset):
                attach = link(seg_of[node.parent], node.offset)
                parent_seg = len(segs) - 1
            seg_of[n] = len(segs)
            segs.append(Seg(names[n], parent_seg, length[n] * unit, _deg_text(attach.T @ rot[n]), False, joint))
            series.append(angles_between(attach.T, node.turns, rot[n]))
        if linked[n] and node.end is not None and _nonzero(node.end):
            link(seg_of[n], node.end)
    meta = {**src.meta, "bvh_metres_per_unit": repr(unit), "bvh_up": up} if src.kind == "BVH" else src.meta
    take = Take("angles", fps_value(src.fps), tuple(s.name for s in segs), name, np.stack(series, axis=1),
                t.translation @ up_m.T * unit, source=Path(src.path).name, meta=meta)
    return Imported(name, tuple(segs), take, _stature(t.rest, src, up_m) * unit)


def _nonzero(v: np.ndarray) -> bool:
    return bool(np.linalg.norm(v) > 1e-12)


def _constant(rest: tuple[str, str, str], frames: int) -> np.ndarray:
    """A fixed segment's angles: exactly the values its rest text reads as."""
    return np.broadcast_to(np.array([float(a) * DEG for a in rest]), (frames, 3))


def _stature(offsets: np.ndarray, src: Source, up_m: np.ndarray) -> float:
    """The rest pose's height (world z extent of joints and End Sites) in file units."""
    pos = np.zeros_like(offsets)
    for i, parent in enumerate(src.parents):
        pos[i] = offsets[i] + (pos[parent] if parent >= 0 else 0.0)
    ends = [pos[i] + end for i, end in enumerate(src.ends) if end is not None]
    z = (np.vstack([pos, *ends]) @ up_m.T)[:, 2]
    return float(z.max() - z.min())


def fps_text(fps: float) -> str:
    """An integer rate when 1 / Frame Time is within 1e-3 of one (0.0083333 s -> 120), else exactly it."""
    return str(round(fps)) if abs(fps - round(fps)) < 1e-3 and round(fps) > 0 else repr(fps)


def fps_value(fps: float) -> float:
    return float(fps_text(fps))


def scene_lines(name: str, of: str, fps: float, take_file: str, frames: tuple[int, int], start: int = 0) -> list[str]:
    """The scene of an imported take: one figure `name : of` at the origin playing it from frame `start`."""
    return [f"scene {name} {{", f"  fps {fps_text(fps)}", f"  frames {frames[0]}..{frames[1]}",
            f"  figure {name} : {of} {{", "    at 0m 0m 0m", "    facing 0deg",
            f'    take "{take_file}"' + (f" from {start}" if start else ""), "  }", "}", ""]


def mar_text(imp: Imported, take_file: str, source: str, up: str, kind: str = "BVH", axes: str = "",
             frames: tuple[int, int] | None = None, start: int = 0, note: str = "") -> str:
    """OUT.mar: the class and a scene playing the take (over `frames`, by default the take's, from frame
    `start`). `axes` says how the file's axes and units were read (by default, from `up`, what `import
    bvh` did); `note` is one more comment line for the header."""
    take, frames_ = imp.take, imp.take.frame_count
    root = imp.segments[0]
    at = take.root_at[0] if take.root_at is not None else np.zeros(3)
    axes = axes or ("BVH +Y up turned to +Z up." if up == "y" else "+Z up as recorded.")
    lines = [
        "marionette 1",
        f"# Imported from `{source}` by `marionette import {kind.lower()}` (docs/interchange.md): "
        f"{sum(1 for s in imp.segments if s.joint)} {kind} joints,",
        f"# {frames_} frame{'s' * (frames_ != 1)} at {fps_text(take.fps)} fps, lengths in metres, {axes}",
        *([f"# {note}"] if note else []),
        "",
        f"class {imp.name} {{",
    ]
    if imp.stature > 0:
        lines.append(f"  stature {num(imp.stature, 'm')}")
        lines.append(f"  default radius {num(max(round(imp.stature * 0.025, 3), 0.001), 'm')}")
    lines.append(f"  root{_rest(root)} rest at {num(at[0], 'm')} {num(at[1], 'm')} {num(at[2], 'm')}")
    for seg in imp.segments[1:]:
        text = f"  segment {seg.name} parent {imp.segments[seg.parent].name} length {num(seg.length, 'm')}"
        text += _rest(seg)
        if seg.locked:
            text += " limit " + " ".join(f"{a} {v}deg..{v}deg" for a, v in zip("xyz", seg.rest, strict=True))
        if seg.joint and seg.joint != seg.name:
            text += f"  # {seg.joint}"
        elif seg.locked:
            text += "  # fixed link"
        lines.append(text)
    lines += ["}", "", *scene_lines(imp.name, imp.name, take.fps, take_file, frames or (0, frames_ - 1), start)]
    return "\n".join(lines)


def _rest(seg: Seg) -> str:
    parts = [f"{a} {v}deg" for a, v in zip("xyz", seg.rest, strict=True) if v != "0" or seg.locked]
    return " rest " + " ".join(parts) if parts else ""


def import_bvh(src: Path, output: Path | None = None, *, length_unit: str = "cm", up: str = "y",
               scale: float = 1.0) -> int:
    """`marionette import bvh`: write OUT.mar and its take; 0 written, 1 bad input (diagnostics
    printed, nothing written). `length_unit` is a key of UNITS, `up` of UP."""
    diags = Diagnostics()
    out = mar_output(output, src, diags)
    data = read_input(src, diags) if out is not None else None
    if out is None or data is None:
        diags.print()
        return Exit.INPUT_ERROR
    name = identifier(out.stem, "figure")
    try:
        imp = convert(parse_bvh(data, str(src)), name, UNITS[length_unit] * scale, up)
    except BvhError as exc:
        report(diags, exc, data)
        diags.print()
        return Exit.INPUT_ERROR
    take_path = out.with_name(f"{out.stem}.npz")
    return write_imported(out, imp, mar_text(imp, take_path.name, src.name, up), "BVH joints")


def write_imported(out: Path, imp: Imported, text: str, joints: str) -> int:
    """OUT.mar (`text`) and its take, then the one line saying so; `joints` names what the segments came
    from ("BVH joints", "joints of /Armature/Skeleton")."""
    take_path = out.with_name(f"{out.stem}.npz")
    save_take(take_path, imp.take)
    write_text_atomic(out, text)
    frames = imp.take.frame_count
    print(f"wrote {out} and {take_path.name} (class {imp.name}: {len(imp.segments)} segments from "
          f"{sum(1 for s in imp.segments if s.joint)} {joints}, {frames} frame{'s' * (frames != 1)} at "
          f"{fps_text(imp.take.fps)} fps)")
    return Exit.OK
