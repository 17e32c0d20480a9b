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

from marionette_lang.core.diagnostics import Diagnostic, Diagnostics, Span
from marionette_lang.core.exits import Exit
from marionette_lang.core.inputs import InputError, path_problem, read_bounded
from marionette_lang.core.outputs import writable_folder, write_text_atomic
from marionette_lang.core.take import Take, save_take
from marionette_lang.interchange.bvh import Bvh, BvhError, parse_bvh
from marionette_lang.runtime.rotations import matrix_euler

UNITS = {"cm": 0.01, "m": 1.0, "mm": 0.001, "in": 0.0254}  # metres per file unit
# World = UP[axis] @ file: with +Y up, (x, y, z) -> (x, -z, y), the standard rotation +90 deg about X.
UP = {"y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), "z": np.eye(3)}
DEG = math.pi / 180.0  # as the compiler converts `deg`, so angles read back from text match exactly
_AXIS = {"X": 0, "Y": 1, "Z": 2}


def identifier(raw: str, fallback: str) -> str:
    """SPEC section 9's rule: lowercase, runs outside [a-z0-9] -> `_`; a leading digit gets `_`."""
    name = re.sub(r"[^a-z0-9]+", "_", raw.lower()) or fallback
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
        diags.sources[error.diagnostics[0].span.path] = data.decode("latin-1")
    for d in error.diagnostics:
        diags.error(d.code, d.message, d.span, d.hint)


def rotations(channels: tuple[str, ...], values: np.ndarray) -> np.ndarray:
    """(3, 3, F): the standard right-handed rotations of the channels, in the order listed.

    Element-major (each matrix entry's frames contiguous, as runtime.fk keeps transforms), and
    multiplying by a rotation about one axis only mixes two columns: a few operations on long
    contiguous rows per channel, several times faster than batched 3x3 products.
    """
    out = np.zeros((3, 3, len(values)))
    out[0, 0] = out[1, 1] = out[2, 2] = 1.0
    for k, name in enumerate(channels):
        if name.endswith("rotation"):
            a = np.radians(values[:, k])
            c, s = np.cos(a), np.sin(a)
            i = _AXIS[name[0]]
            j, n = (i + 1) % 3, (i + 2) % 3
            cj, cn = out[:, j].copy(), out[:, n]
            out[:, j] = cj * c + cn * s
            out[:, n] = cn * c - cj * s
    return out


def angles_between(before: np.ndarray, turns: np.ndarray, after: np.ndarray) -> np.ndarray:
    """(F, 3) angles of `before @ turns[f] @ after`, continuous over frames."""
    m = np.einsum("jkf,kl->jlf", np.tensordot(before, turns, axes=(1, 0)), after)
    angles = matrix_euler(m.transpose(2, 0, 1))
    step = np.diff(angles, axis=0)  # np.unwrap's rule, in fewer passes: no step beyond half a turn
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
class Imported:
    name: str
    segments: tuple[Seg, ...]
    take: Take
    stature: float


def _deg_text(m: np.ndarray) -> tuple[str, str, str]:
    a = np.degrees(matrix_euler(m))
    return num(float(a[0])), num(float(a[1])), num(float(a[2]))


def _offsets(bvh: Bvh) -> np.ndarray:
    """(J, 3) offsets in file units, with constant position channels of non-root joints folded in."""
    out = np.array([j.offset for j in bvh.joints], dtype=np.float64)
    for i, joint in enumerate(bvh.joints[1:], start=1):
        for k, ch in enumerate(joint.channels):
            if not ch.endswith("position"):
                continue
            col = bvh.motion[:, joint.column + k]
            moved = np.flatnonzero(np.abs(col - col[0]) > 1e-9 * max(1.0, abs(col[0])))
            if moved.size:
                f = int(moved[0])
                line = int(bvh.frame_lines[f])
                raise BvhError([Diagnostic(
                    "error", "E104", f"joint `{joint.name}` moves along its {ch} channel (frame {f}, line {line}); "
                    "a segment has a fixed length", Span(bvh.path, joint.span.line, joint.span.col,
                                                         joint.span.end_line, joint.span.end_col),
                    "re-export with position channels on the root only")])
            out[i, _AXIS[ch[0]]] += col[0]
    return out


def convert(bvh: Bvh, name: str, unit: float, up: str) -> Imported:
    """The class and its take; positions are reproduced exactly by SPEC section 5's FK."""
    joints, frames, up_m = bvh.joints, len(bvh.motion), UP[up]
    offsets = _offsets(bvh)
    kids: list[list[int]] = [[] for _ in joints]
    for i, j in enumerate(joints[1:], start=1):
        kids[j.parent].append(i)
    ends = [np.array(j.end_site) if j.end_site is not None else None for j in joints]
    # A BVH root named `root` (as `export bvh` writes it) is the figure's root, which has length 0.
    merged = identifier(joints[0].name, "joint") == "root"
    length, rot, linked = [0.0] * len(joints), [np.eye(3)] * len(joints), [False] * len(joints)
    for i in range(len(joints)):
        targets = [offsets[c] for c in kids[i]] + ([ends[i]] if ends[i] is not None else [])
        if not (i == 0 and merged) and targets and _nonzero(targets[0]) and all(
                np.array_equal(t, targets[0]) for t in targets):
            length[i], rot[i] = float(np.linalg.norm(targets[0])), align(targets[0])
        else:  # children at different offsets (or none): length 0, links to the ones off the joint
            linked[i] = any(_nonzero(t) for t in targets)
    names = unique([identifier(j.name, "joint") for j in joints[merged:]], {"root"})
    names = ["root", *names] if merged else names
    # Links in the order they are declared: before the child they lead to, or after their joint for an End Site.
    wanted = []
    for i, j in enumerate(joints):
        if i and linked[j.parent] and _nonzero(offsets[i]):
            wanted.append(f"{names[j.parent]}_to_{names[i]}")
        if linked[i] and ends[i] is not None and _nonzero(ends[i]):
            wanted.append(f"{names[i]}_to_end")
    link_names = iter(unique(wanted, set(names)))
    segs: list[Seg] = [Seg("root", -1, 0.0, _deg_text(up_m), False, joints[0].name if merged else "")]
    series = [_constant(segs[0].rest, frames)]  # per segment: (F, 3) radians
    seg_of = [0] * len(joints)

    def link(parent: int, offset: np.ndarray) -> np.ndarray:
        a = align(offset)
        segs.append(Seg(next(link_names), parent, float(np.linalg.norm(offset)) * unit, _deg_text(a), True, ""))
        series.append(_constant(segs[-1].rest, frames))
        return a

    for i, joint in enumerate(joints):
        turns = rotations(joint.channels, bvh.motion[:, joint.column: joint.column + len(joint.channels)])
        if i == 0 and merged:
            series[0] = angles_between(up_m, turns, np.eye(3))
        else:
            parent_seg, attach = (0, np.eye(3)) if i == 0 else (seg_of[joint.parent], rot[joint.parent])
            if i and linked[joint.parent] and _nonzero(offsets[i]):
                attach = link(seg_of[joint.parent], offsets[i])
                parent_seg = len(segs) - 1
            seg_of[i] = len(segs)
            segs.append(Seg(names[i], parent_seg, length[i] * unit, _deg_text(attach.T @ rot[i]), False, joint.name))
            series.append(angles_between(attach.T, turns, rot[i]))
        end = ends[i]
        if linked[i] and end is not None and _nonzero(end):
            link(seg_of[i], end)
    translation = np.broadcast_to(offsets[0], (frames, 3)).copy()
    for k, ch in enumerate(joints[0].channels):
        if ch.endswith("position"):
            translation[:, _AXIS[ch[0]]] += bvh.motion[:, joints[0].column + k]
    take = Take("angles", fps_value(bvh.fps), tuple(s.name for s in segs), name, np.stack(series, axis=1),
                translation @ up_m.T * unit, source=Path(bvh.path).name,
                meta={"bvh_frame_time": repr(bvh.frame_time), "bvh_metres_per_unit": repr(unit), "bvh_up": up})
    return Imported(name, tuple(segs), take, _stature(offsets, bvh, up_m) * unit)


def _nonzero(v: np.ndarray) -> bool:
    return bool(np.linalg.norm(v) > 1e-12)


def _constant(rest: tuple[str, str, str], frames: int) -> np.ndarray:
    """A fixed segment's angles: exactly the values its rest text reads as."""
    return np.broadcast_to(np.array([float(a) * DEG for a in rest]), (frames, 3))


def _stature(offsets: np.ndarray, bvh: Bvh, up_m: np.ndarray) -> float:
    """The rest pose's height (world z extent of joints and End Sites) in file units."""
    pos = np.zeros_like(offsets)
    joints = bvh.joints
    for i, j in enumerate(joints):
        pos[i] = offsets[i] + (pos[j.parent] if j.parent >= 0 else 0.0)
    ends = [pos[i] + np.array(j.end_site) for i, j in enumerate(joints) if j.end_site is not None]
    z = (np.vstack([pos, *ends]) @ up_m.T)[:, 2]
    return float(z.max() - z.min())


def fps_text(fps: float) -> str:
    """An integer rate when 1 / Frame Time is within 1e-3 of one (0.0083333 s -> 120), else exactly it."""
    return str(round(fps)) if abs(fps - round(fps)) < 1e-3 and round(fps) > 0 else repr(fps)


def fps_value(fps: float) -> float:
    return float(fps_text(fps))


def mar_text(imp: Imported, take_file: str, source: str, up: str) -> str:
    take, frames = imp.take, imp.take.frame_count
    root = imp.segments[0]
    at = take.root_at[0] if take.root_at is not None else np.zeros(3)
    lines = [
        "marionette 1",
        f"# Imported from `{source}` by `marionette import bvh` (docs/interchange.md): "
        f"{sum(1 for s in imp.segments if s.joint)} BVH joints,",
        f"# {frames} frames at {fps_text(take.fps)} fps, lengths in metres, "
        + ("BVH +Y up turned to +Z up." if up == "y" else "+Z up as recorded."),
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
    lines += ["}", "", f"scene {imp.name} {{", f"  fps {fps_text(take.fps)}", f"  frames 0..{frames - 1}",
              f"  figure {imp.name} : {imp.name} {{", "    at 0m 0m 0m", "    facing 0deg",
              f'    take "{take_file}"', "  }", "}", ""]
    return "\n".join(lines)


def _rest(seg: Seg) -> str:
    parts = [f"{a} {v}deg" for a, v in zip("xyz", seg.rest, strict=True) if v != "0" or seg.locked]
    return " rest " + " ".join(parts) if parts else ""


def import_bvh(src: Path, output: Path | None = None, *, length_unit: str = "cm", up: str = "y",
               scale: float = 1.0) -> int:
    """`marionette import bvh`: write OUT.mar and its take; 0 written, 1 bad input (diagnostics
    printed, nothing written). `length_unit` is a key of UNITS, `up` of UP."""
    diags = Diagnostics()
    out = output_path(output, src, ".mar", diags)
    if out is not None and '"' in out.stem:
        diags.error("E060", f"cannot write `{out}`: the take's name would hold a double quote", None,
                    "pick an output name without `\"`")
        out = None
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
    text = mar_text(imp, take_path.name, src.name, up)
    save_take(take_path, imp.take)
    write_text_atomic(out, text)
    frames = imp.take.frame_count
    print(f"wrote {out} and {take_path.name} (class {name}: {len(imp.segments)} segments from "
          f"{sum(1 for s in imp.segments if s.joint)} BVH joints, {frames} frame{'s' * (frames != 1)} at "
          f"{fps_text(imp.take.fps)} fps)")
    return Exit.OK
