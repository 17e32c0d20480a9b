"""`marionette import usd`: a UsdSkel skeleton and its animation become a class, a take and a `.mar`.

docs/interchange.md ("USD to a class and a take") is the user's account. The stage is read with
pxr: the skeleton's joints in world space at every time sample (UsdSkel's skeleton-space
transforms times the prim's local-to-world transform, so the SkelRoot's and any ancestor's
placement are kept), in our +Z-up metres (the stage's metersPerUnit and upAxis). Each joint J
gets the constant frame change `B_J = rest_J^T` (its world rotation in the skeleton's rest pose),
which turns every joint into what a BVH joint is: a local position in its parent's frame and a
turn that is the identity at rest. `bvh_tree.rooted` and `bvh_import.convert_source` then make the
class and the take exactly as `import bvh` does, with a fixed rotation per segment pointing its
+Z at its child (Blender's bones run along +Y; ours along +Z). Only Skeleton prims are read:
meshes, points, curves, cameras and anything else on the stage are ignored.

Errors: E113 (not a USD stage), E114 (no skeleton, several, or `--skeleton` names none), E120
(a skeleton or animation a class and a take cannot hold), each located in a `.usda` file at the
prim or attribute it is about (a crate file at its first line).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.exits import Exit
from marionette_lang.core.inputs import InputError, read_bounded
from marionette_lang.interchange.bvh import decode
from marionette_lang.interchange.bvh_import import (
    UP,
    Source,
    convert_source,
    identifier,
    mar_output,
    mar_text,
    read_input,
    write_imported,
)
from marionette_lang.interchange.bvh_tree import rooted

MAX_USD_BYTES = 1 << 31  # 2 GB: a larger file is refused before pxr reads it
MAX_FRAMES = 10_000_000  # as `import bvh`
MOVES = 1e-5  # a joint moves when its position in its parent's frame strays this far (of the skeleton's size)
SNAP = 1e-7  # metres: offsets are rounded to this, and a joint's children closer than this share one offset
EVEN = 1e-6  # a sample is on the grid of the smallest step when within this fraction of a step of it
USD_DEFAULT_METRES = 0.01  # UsdGeom's metersPerUnit when a stage does not author it


class UsdImportError(Exception):
    """One located problem: code, message, the prim path (or attribute) it is about, and a hint."""

    def __init__(self, code: str, message: str, where: str | None = None, hint: str | None = None,
                 line_col: tuple[int, int] | None = None) -> None:
        super().__init__(message)
        self.code, self.message, self.where, self.hint, self.line_col = code, message, where, hint, line_col


@dataclass(frozen=True, eq=False)
class UsdSkeleton:
    """A skeleton read from a stage, as a Source, with where its samples sit on the stage's timeline."""

    source: Source
    prim: str  # the Skeleton prim's path
    frames: tuple[int, int] | None  # the scene's frames when time codes are its frames, else None (0..N-1)
    start: int  # the scene frame of the take's first sample
    metres: float  # metres per stage unit
    up: str  # the stage's upAxis, "Y" or "Z"
    animated: bool  # False: no animation, the skeleton's pose at the default time


def _joint_name(token: str) -> str:
    """A joint's name: the last element of its path (`Hips/Spine/Chest` -> `Chest`)."""
    return token.rstrip("/").rsplit("/", 1)[-1] or token


def _open(path: Path) -> object:
    from pxr import Tf, Usd

    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise _not_usd(path, str(exc)) from None
    except Exception as exc:  # whatever else the library raises on a damaged file
        raise UsdImportError("E113", f"not a USD stage: {type(exc).__name__}: {exc}", None, _NOT_USD) from None
    if stage is None:
        raise UsdImportError("E113", "not a USD stage: pxr could not open it", None, _NOT_USD)
    return stage


_NOT_USD = "give a .usd, .usda, .usdc or .usdz file (Blender: File > Export > Universal Scene Description)"


def _not_usd(path: Path, text: str) -> UsdImportError:
    """pxr's error as one line: the first quoted reason, located when the text parser says where."""
    reasons = re.findall(r" : '(.*?)'\s*$", text, flags=re.M) or [text.strip().splitlines()[-1] if text.strip()
                                                                   else "pxr could not open it"]
    why = reasons[0]
    if "Cannot determine file format" in why:
        return UsdImportError("E113", f"not a USD file: `{path.name}` has no USD extension", None, _NOT_USD)
    m = re.search(r"'[^'\n]*?:(\d+):(\d+): ([^'\n]*)", text)  # the text parser's `path:line:col: why`
    if m:
        return UsdImportError("E113", f"not a USD stage: {m[3].strip()}", None, _NOT_USD, (int(m[1]), int(m[2])))
    return UsdImportError("E113", f"not a USD stage: {why.replace('@', '`')}", None, _NOT_USD)


def skeletons(stage: object) -> list[object]:
    """The stage's Skeleton prims, in traversal order (instance proxies included)."""
    from pxr import Usd, UsdSkel

    return [p for p in Usd.PrimRange.Stage(stage, Usd.TraverseInstanceProxies()) if p.IsA(UsdSkel.Skeleton)]


def _choose(stage: object, wanted: str | None) -> object:
    found = skeletons(stage)
    listed = ", ".join(str(p.GetPath()) for p in found[:8]) + (", ..." if len(found) > 8 else "")
    if wanted is not None:
        match = [p for p in found if str(p.GetPath()) == wanted.rstrip("/") or p.GetName() == wanted]
        if len(match) == 1:
            return match[0]
        if not found:
            raise UsdImportError("E114", f"--skeleton `{wanted}`: the stage has no UsdSkel Skeleton", None,
                                 "export the armature (Blender: Export Armatures) or pick another file")
        raise UsdImportError("E114", f"--skeleton `{wanted}` is " + ("not one skeleton's path" if match else
                                                                       "not a Skeleton prim of the stage"),
                             None, f"skeletons: {listed}")
    if not found:
        raise UsdImportError("E114", "the stage has no UsdSkel Skeleton to import", None,
                             "export the armature with the stage (Blender: Export Armatures), or give the "
                             "file that holds it")
    if len(found) > 1:
        raise UsdImportError("E114", f"the stage has {len(found)} skeletons: {listed}", str(found[1].GetPath()),
                             f"say which with --skeleton {found[0].GetPath()}")
    return found[0]


def _times(prim: object, anim: object) -> list[float]:
    """The time codes to sample: the animation's joint transform samples and those of every animated
    transform above the skeleton (a Blender armature object's motion, say)."""
    from pxr import UsdGeom

    times = set(anim.GetJointTransformTimeSamples()) if anim else set()
    p = prim
    while p and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable):
            own = UsdGeom.Xformable(p).GetTimeSamples()
            if len(own) > 1:
                times.update(own)
        p = p.GetParent()
    return sorted(times)


def _grid(times: list[float], where: str) -> tuple[list[float], float]:
    """Every time code of the samples' grid, first to last, and its step (the smallest gap between samples);
    E120 when a sample is off that grid. Exporters leave out samples where nothing changes (Blender does):
    the frames between are what USD interpolates there, as every consumer plays them."""
    if len(times) < 2:
        return times, 1.0
    step = float(np.diff(times).min())
    k = (np.array(times) - times[0]) / step
    off = np.flatnonzero(np.abs(k - np.round(k)) > EVEN)
    if off.size:
        n = int(off[0])
        raise UsdImportError("E120", f"the animation's time samples are not on one grid: {times[n]:g} after "
                             f"{times[n - 1]:g}, with samples {step:g} time codes apart elsewhere", where,
                             "a take has one sample per frame: bake the animation at every frame (Blender: "
                             "Export Animation, with the scene's frame step 1)")
    count = round(float(k[-1])) + 1
    if count > MAX_FRAMES:
        raise UsdImportError("E120", f"{count:,} frames of time samples: more than {MAX_FRAMES:,}", where)
    return [times[0] + n * step for n in range(count)], step


def _polar(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the nearest rotations: scale and float noise taken out of a transform's 3x3 part."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    bad = np.linalg.det(r) < 0
    if np.any(bad):  # a mirroring transform: keep the rotation nearest it
        u[bad, :, -1] *= -1.0
        r = u @ vt
    return r


def read_skeleton(path: Path, wanted: str | None = None) -> UsdSkeleton:
    """The skeleton of the stage at `path` (the only one, or `wanted`) as a Source in metres, +Z up.
    Raises UsdImportError."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = _open(path)
    prim = _choose(stage, wanted)
    where = str(prim.GetPath())
    cache = UsdSkel.Cache()
    query = cache.GetSkelQuery(UsdSkel.Skeleton(prim))
    tokens = [str(t) for t in query.GetJointOrder()] if query else []
    if not tokens:
        raise UsdImportError("E120", f"skeleton `{where}` has no joints", where, "author its `joints`")
    ok, why = query.GetTopology().Validate()
    if not ok:
        raise UsdImportError("E120", f"skeleton `{where}`: {why.strip()}", where,
                             "list joints by path, each after its parent (`Hips`, `Hips/Spine`, ...)")
    parents = tuple(int(p) for p in query.GetTopology().GetParentIndices())
    roots = [tokens[j] for j, p in enumerate(parents) if p < 0]
    if len(roots) > 1:
        raise UsdImportError("E120", f"skeleton `{where}` has {len(roots)} root joints ({', '.join(roots[:6])}): "
                             "a class has one root", where,
                             "parent the others under one joint (in Blender: one root bone)")
    anim = query.GetAnimQuery()
    times = _times(prim, anim)
    anim_where = str(anim.GetPrim().GetPath()) if anim else where
    times, step = _grid(times, anim_where)
    animated = bool(times)
    codes = [Usd.TimeCode(t) for t in times] or [Usd.TimeCode.Default()]
    metres = float(UsdGeom.GetStageMetersPerUnit(stage)) if stage.HasAuthoredMetadata("metersPerUnit") \
        else USD_DEFAULT_METRES
    up = str(UsdGeom.GetStageUpAxis(stage))
    turn = UP["y"] if up == "Y" else UP["z"]
    xforms = UsdGeom.XformCache()
    skel, world_rot = [], []
    for code in codes:
        xforms.SetTime(code)
        world = np.array(query.ComputeJointSkelTransforms(code)) @ np.array(xforms.GetLocalToWorldTransform(prim))
        skel.append(world)
    mats = np.stack(skel)  # (F, J, 4, 4), row vectors: position is row 3
    bad = np.flatnonzero(~np.isfinite(mats).all(axis=(1, 2, 3)))
    if bad.size:
        raise UsdImportError("E120", f"the joint transforms are not finite numbers at time code "
                             f"{times[int(bad[0])] if times else 'default'}", anim_where,
                             "re-export the animation: every translation, rotation and scale a number")
    at = np.einsum("ij,fkj->fki", turn, mats[:, :, 3, :3]) * metres  # (F, J, 3) metres, +Z up
    world_rot = _polar(np.einsum("ij,fkjl->fkil", turn, mats[:, :, :3, :3].transpose(0, 1, 3, 2)))
    xforms.SetTime(codes[0])  # the pose whose joint frames become the class's: the bind pose, else the rest pose
    bind = np.array(query.GetJointWorldBindTransforms()) if query.HasBindPose() else None
    rest = (bind if bind is not None and len(bind) == len(tokens) else np.array(
        query.ComputeJointSkelTransforms(codes[0], True))) @ np.array(xforms.GetLocalToWorldTransform(prim))
    rest_rot = _polar(np.einsum("ij,kjl->kil", turn, rest[:, :3, :3].transpose(0, 2, 1)))
    frame = np.einsum("fkij,klj->fkil", world_rot, rest_rot)  # R_J(f) B_J: the identity at rest
    source = _source(path, tokens, parents, at, frame, where, anim_where)
    tcps = float(stage.GetTimeCodesPerSecond())
    fps = tcps / step
    if not 0.001 <= fps <= 100_000:
        raise UsdImportError("E120", f"{fps:g} samples per second (timeCodesPerSecond {tcps:g}, a sample every "
                             f"{step:g} time codes) is outside a scene's 0.001..100,000 fps", anim_where)
    sampled = f"{times[0]:g}..{times[-1]:g} step {step:g}" if times else "default"
    source = Source(source.path, source.kind, source.names, source.parents, source.ends, source.tree, fps,
                    len(codes), {"usd_skeleton": where, "usd_metres_per_unit": repr(metres), "usd_up": up,
                                 "usd_time_codes": sampled})
    return UsdSkeleton(source, where, *_timeline(stage, times, step), metres, up, animated)


def _timeline(stage: object, times: list[float], step: float) -> tuple[tuple[int, int] | None, int]:
    """The scene's frames and the frame the take starts on. Time code = frame, as our stages are written,
    when the samples are one time code apart on whole codes from 0 on (or there are none): the scene spans
    the stage's start..end time codes and the samples. Otherwise frames 0..N-1, as `import bvh` writes."""
    if times and not (abs(step - 1.0) <= EVEN and float(times[0]).is_integer() and times[0] >= 0):
        return None, 0
    span: list[int] = [int(times[0]), int(times[0]) + len(times) - 1] if times else []
    if stage.HasAuthoredMetadata("startTimeCode") and stage.HasAuthoredMetadata("endTimeCode"):
        s, e = stage.GetStartTimeCode(), stage.GetEndTimeCode()
        if float(s).is_integer() and float(e).is_integer() and 0 <= s <= e:
            span += [int(s), int(e)]
    if not span:
        return None, 0
    return (min(span), max(span)), int(times[0]) if times else 0


def _source(path: Path, tokens: list[str], parents: tuple[int, ...], at: np.ndarray, frame: np.ndarray,
            where: str, anim_where: str) -> Source:
    """Joints as `import bvh` sees them: local positions in the parent's frame and turns. A leaf joint that
    is its parent's only child becomes that joint's End Site (the tip of its segment)."""
    count = len(tokens)
    size = max(1e-3, float(np.ptp(at[0], axis=0).max()))
    pos: list[np.ndarray] = []
    turns: list[np.ndarray] = []
    for j, p in enumerate(parents):
        if p < 0:
            pos.append(at[:, j])
            turns.append(frame[:, j].transpose(1, 2, 0))
            continue
        back = frame[:, p].transpose(0, 2, 1)  # R'_P^T
        pos.append(np.einsum("fij,fj->fi", back, at[:, j] - at[:, p]))
        turns.append(np.einsum("fij,fjk->ikf", back, frame[:, j]))
    movers = []
    for j in range(1, count):
        local = pos[j]
        mean = local.mean(axis=0)
        stray = np.linalg.norm(local - mean, axis=1)
        if float(stray.max(initial=0.0)) > MOVES * size:
            movers.append(j)
            continue
        pos[j] = np.broadcast_to(np.round(mean / SNAP) * SNAP + 0.0, local.shape)  # to 0.1 um: float noise gone
    for j in movers:
        if parents[j] != 0 or len(movers) > 1:
            other = next(tokens[k] for k in movers if k != j) if len(movers) > 1 else None
            raise UsdImportError(
                "E120", f"joint `{tokens[j]}` moves relative to its parent `{tokens[parents[j]]}` (by "
                f"{float(np.ptp(pos[j], axis=0).max()):.3g} m); " + (f"so does `{other}`" if other else
                                                                     "it is not a child of the root joint"),
                anim_where, "a segment has a fixed length: only one joint, a child of the root joint, may move "
                "(it carries the figure's root motion)")
    kids: list[list[int]] = [[] for _ in tokens]
    for j, p in enumerate(parents):
        if p >= 0:
            kids[p].append(j)
    for j in range(count):  # a joint's children within SNAP of one another hang from one point
        for a, b in ((kids[j][0], k) for k in kids[j][1:]):
            if a not in movers and b not in movers and np.linalg.norm(pos[a][0] - pos[b][0]) < SNAP:
                pos[b] = pos[a]
    dropped = {j for j in range(1, count) if not kids[j] and len(kids[parents[j]]) == 1 and j not in movers}
    keep = [j for j in range(count) if j not in dropped]
    new = {old: n for n, old in enumerate(keep)}
    ends = [pos[kids[j][0]][0] if kids[j] and kids[j][0] in dropped else None for j in keep]
    kept_parents = tuple(new[parents[j]] if parents[j] >= 0 else -1 for j in keep)
    tree = rooted(kept_parents, [pos[j] for j in keep], [turns[j] for j in keep], ends,
                  new[movers[0]] if movers else None)
    return Source(str(path), "USD", tuple(_joint_name(tokens[j]) for j in keep), kept_parents, tuple(ends), tree,
                  0.0, len(at), {})


def locate(text: str | None, where: str | None, shown: str) -> Span:
    """Where a prim is declared in a `.usda` text: each name of its path found in turn (`def ... "NAME"`),
    else the file's first line."""
    line, col, end = 1, 1, 2
    if text is not None and where:
        at = 0
        for name in where.strip("/").split("/"):
            m = re.compile(r'\b(?:def|over|class)\b[^"\n]*"' + re.escape(name) + '"').search(text, at)
            if m is None:
                break
            at = m.end()
            line = text.count("\n", 0, m.start()) + 1
            col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
            end = col + (m.end() - m.start())
    return Span(shown, line, col, line, end)


def _usda_text(path: Path) -> str | None:
    """The file's text when it is a text layer (`#usda`), for locating messages in it."""
    try:
        data = read_bounded(path, MAX_USD_BYTES)
    except InputError:
        return None
    return decode(data) if data.startswith(b"#usda") else None


def import_usd(src: Path, output: Path | None = None, *, skeleton: str | None = None, onto: str | None = None,
               species: str | None = None, map_file: str | None = None, ignore_limits: bool = False) -> int:
    """`marionette import usd`: write OUT.mar and its take (the skeleton's own class, or with `onto` the
    motion retargeted onto a declared class); 0 written, 1 bad input (diagnostics printed, nothing written)."""
    diags = Diagnostics()
    out = mar_output(output, src, diags)
    target = None
    if out is not None and onto is not None:
        from marionette_lang.interchange.retarget_import import find_target

        target = find_target(onto, species, out, diags)
        if target is None:
            out = None
    if out is not None and read_input(src, diags, MAX_USD_BYTES) is None:
        out = None
    if out is None:
        diags.print()
        return Exit.INPUT_ERROR
    try:
        read = read_skeleton(src, skeleton)
    except UsdImportError as exc:
        text = _usda_text(src)
        span = locate(text, exc.where, str(src))
        if exc.line_col is not None:
            span = Span(str(src), exc.line_col[0], exc.line_col[1], exc.line_col[0], exc.line_col[1] + 1)
        if text is not None:
            diags.sources[str(src)] = text
        diags.error(exc.code, exc.message, span, exc.hint)
        diags.print()
        return Exit.INPUT_ERROR
    name = identifier(out.stem, "figure")
    imp = convert_source(read.source, name, 1.0, "z")
    take_path = out.with_name(f"{out.stem}.npz")
    if target is not None:
        from marionette_lang.interchange.retarget_import import write_onto

        return write_onto(read.source, imp, target, out, map_file=map_file, ignore_limits=ignore_limits,
                          meta=read.source.meta, diags=diags, scene=read.frames, start=read.start)
    axes = ("+Y up turned to +Z up" if read.up == "Y" else "+Z up as authored") + (
        f", {read.metres:g} m per stage unit." if read.metres != 1.0 else ".")
    note = f"Skeleton {read.prim}" + ("" if read.animated else ", not animated: its rest pose") + "."
    text = mar_text(imp, take_path.name, src.name, "z", "USD", axes, read.frames, read.start, note)
    return write_imported(out, imp, text, f"joints of {read.prim}")
