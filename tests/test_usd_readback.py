"""Compiled examples read back with pxr and checked against the source numbers.

Everything the compiler writes is compared with what the `.mar` text says, through USD's own
evaluation (UsdSkel.Cache / SkeletonQuery, UsdGeom.XformCache, GfCamera). The reference side is
independent of the implementation: this file reads the sources itself (a small tokenizer and
reader for the parts of SPEC sections 2 to 4 that carry numbers), resolves bodies, poses and
scripts itself, and does SPEC section 5's forward kinematics and linear inbetweening itself. It
never imports `marionette_lang.runtime`, and imports `marionette_lang.usd` only to test the
writer's self-check. The compiler's IR is compared with this reading as a separate check.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, UsdValidation, Vt

import marionette_lang
from marionette_lang.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]
# Examples driven by keyframe scripts: the independent reader below re-derives their motion from the
# source text. Walks and takes are generated or recorded motion; tests/test_walk*.py and test_bvh.py
# check them against their own references.
EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.mar")
                  if not any(w in p.read_text(encoding="utf-8") for w in ("walk {", "take \"")))
STD = Path(marionette_lang.__file__).resolve().parent / "std"
TOL = 1e-5  # metres (positions) and radians (angles); float32 arrays in the file set the floor

assert EXAMPLES, "no examples/*.mar found"


# ------------------------------------------------------------------------------------------------
# A small, independent reader of .mar sources: tokens -> nested statements -> numbers.
# ------------------------------------------------------------------------------------------------

_TOKEN = re.compile(r"""
    (?P<str>"[^"\n]*")
  | (?P<comment>\#[^\n]*)
  | (?P<cont>\\\r?\n)
  | (?P<sep>\r?\n|;)
  | (?P<ws>[ \t\f\r]+)
  | (?P<punct>\.\.|[{}:>])
  | (?P<num>[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?(?:[A-Za-z%]+(?:/[A-Za-z]+)?)?)
  | (?P<name>[a-z_][a-z0-9_]*(?:\.[a-z_][a-z0-9_]*)*)
""", re.X)

_UNITS = {"m": ("length", 1.0), "cm": ("length", 0.01), "mm": ("length", 0.001),
          "deg": ("angle", math.pi / 180.0), "rad": ("angle", 1.0), "fps": ("rate", 1.0), "Hz": ("rate", 1.0)}


@dataclass
class Stmt:
    words: list[str]
    block: list[Stmt] | None = None


def _tokens(text: str) -> list[str]:
    out: list[str] = []
    pos = 0
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        assert m is not None, f"test reader cannot tokenize {text[pos:pos + 30]!r}"
        pos = m.end()
        kind = m.lastgroup
        if kind == "sep":
            out.append(";")
        elif kind in ("str", "punct", "num", "name"):
            out.append(m.group())
    return out


def _statements(toks: list[str], i: int = 0) -> tuple[list[Stmt], int]:
    stmts: list[Stmt] = []
    cur: list[str] = []
    while i < len(toks):
        tok = toks[i]
        if tok == ";":
            if cur:
                stmts.append(Stmt(cur))
            cur = []
            i += 1
        elif tok == "{":
            block, i = _statements(toks, i + 1)
            stmts.append(Stmt(cur, block))
            cur = []
        elif tok == "}":
            if cur:
                stmts.append(Stmt(cur))
            return stmts, i + 1
        else:
            cur.append(tok)
            i += 1
    if cur:
        stmts.append(Stmt(cur))
    return stmts, i


def num(tok: str, kind: str | None) -> float:
    """A number in base units (m, rad, fps); `kind` None means a bare number."""
    m = re.fullmatch(r"([+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?)(.*)", tok)
    assert m is not None, tok
    value, unit = float(m.group(1)), m.group(2)
    if not unit:
        assert kind in (None, "rate"), f"{tok} lacks a {kind} unit"
        return value
    unit_kind, factor = _UNITS[unit]
    assert unit_kind == kind, f"{tok} is not a {kind}"
    return value * factor


@dataclass
class SegSrc:
    parent: str | None
    length: float
    rest: list[float]


@dataclass
class BodySrc:
    name: str
    class_name: str
    kind: str
    stature: float | None
    root_at: tuple[float, float, float]
    segs: dict[str, SegSrc]  # declaration order (root first)

    def children(self, name: str) -> list[str]:
        return [n for n, s in self.segs.items() if s.parent == name]

    def joints(self) -> list[tuple[str, str, str | None]]:
        """(USD joint path, segment name, parent path) in DFS order with `<leaf>_end` end joints."""
        out: list[tuple[str, str, str | None]] = []

        def visit(name: str, parent_path: str | None) -> None:
            path = name if parent_path is None else f"{parent_path}/{name}"
            out.append((path, name, parent_path))
            kids = self.children(name)
            if not kids:
                out.append((f"{path}/{name}_end", f"{name}_end", path))
            for kid in kids:
                visit(kid, path)

        visit("root", None)
        return out


@dataclass
class PoseSrc:
    base: str | None
    items: list[list[str]]


@dataclass
class ScriptSrc:
    fps: float | None
    keys: list[tuple[str, int]]  # (pose, then N)

    def key_frames(self) -> list[int]:
        """SPEC section 3: `then N` puts N generated frames between a key and the next."""
        frames, frame = [], 0
        for n, (_, then) in enumerate(self.keys):
            frames.append(frame)
            if n < len(self.keys) - 1:
                frame += then + 1
        return frames


@dataclass
class FigureSrc:
    name: str
    base: str
    at: tuple[float, float, float] = (0.0, 0.0, 0.0)
    facing: float = 0.0
    plays: list[tuple[str, int]] = field(default_factory=list)


@dataclass
class CameraSrc:
    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    viewbox: tuple[float, float, float] = (0.1, 100.0, 0.0828)  # near, far, size: docs/language.md's default


@dataclass
class SceneSrc:
    name: str
    fps: float = 30.0
    frames: tuple[int, int] | None = None
    figures: list[FigureSrc] = field(default_factory=list)
    cameras: list[CameraSrc] = field(default_factory=list)


@dataclass
class Source:
    bodies: dict[str, list[Stmt]] = field(default_factory=dict)
    body_base: dict[str, tuple[str, str | None]] = field(default_factory=dict)  # name -> (kind, base)
    poses: dict[str, PoseSrc] = field(default_factory=dict)
    scripts: dict[str, ScriptSrc] = field(default_factory=dict)
    scenes: list[SceneSrc] = field(default_factory=list)  # of the root file only

    # -- loading --------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: Path) -> Source:
        src = cls()
        src._read(path.resolve(), root=True, seen=set())
        return src

    def _read(self, path: Path, root: bool, seen: set[Path]) -> None:
        if path in seen:
            return
        seen.add(path)
        stmts, _ = _statements(_tokens(path.read_text(encoding="utf-8")))
        for st in stmts:
            w = st.words
            if w[0] == "use":
                target = STD / f"{w[1].split('.', 1)[1]}.mar" if w[1].startswith("std.") \
                    else path.parent / w[1].strip('"')
                self._read(target.resolve(), False, seen)
            elif w[0] in ("class", "species"):
                self.bodies[w[1]] = st.block or []
                self.body_base[w[1]] = (w[0], w[3] if len(w) > 3 and w[2] == ":" else None)
            elif w[0] == "pose":
                base = w[3] if len(w) > 3 and w[2] == ":" else None
                self.poses[w[1]] = PoseSrc(base, [s.words for s in st.block or []])
            elif w[0] == "script":
                fps, keys = None, []
                for s in st.block or []:
                    if s.words[0] == "fps":
                        fps = num(s.words[1], "rate")
                    elif s.words[0] == "key":
                        keys.append((s.words[1], int(s.words[3]) if len(s.words) > 3 else 0))
                self.scripts[w[1]] = ScriptSrc(fps, keys)
            elif w[0] == "scene" and root:
                self.scenes.append(self._scene(w[1], st.block or []))

    def _scene(self, name: str, block: list[Stmt]) -> SceneSrc:
        scene = SceneSrc(name)
        for st in block:
            w = st.words
            if w[0] == "fps":
                scene.fps = num(w[1], "rate")
            elif w[0] == "frames":
                scene.frames = (int(w[1]), int(w[3]))
            elif w[0] == "figure":
                fig = FigureSrc(w[1], w[3])
                for s in st.block or []:
                    v = s.words
                    if v[0] == "at":
                        fig.at = (num(v[1], "length"), num(v[2], "length"), num(v[3], "length"))
                    elif v[0] == "facing":
                        fig.facing = num(v[1], "angle")
                    elif v[0] == "play":
                        fig.plays.append((v[1], int(v[3])))
                scene.figures.append(fig)
            elif w[0] == "camera":
                v = (st.block or [Stmt([])])[0].words
                if v[0] == "from":
                    xyz = [num(t, "length") for t in v[1:4] + v[6:9]]
                    scene.cameras.append(CameraSrc(w[1], tuple(xyz[:3]), tuple(xyz[3:])))  # type: ignore[arg-type]
                else:
                    parts = {v[i]: num(v[i + 1], "length" if v[i] == "radius" else "angle")
                             for i in range(1, len(v), 2)}
                    lon, lat, r = parts.get("lon", 0.0), parts.get("lat", 0.0), parts["radius"]
                    eye = (r * math.cos(lat) * math.cos(lon), r * math.cos(lat) * math.sin(lon), r * math.sin(lat))
                    scene.cameras.append(CameraSrc(w[1], eye, (0.0, 0.0, 0.0)))
                for s in (st.block or [])[1:]:
                    if s.words[0] == "viewbox":
                        scene.cameras[-1].viewbox = tuple(num(t, "length") for t in s.words[1:4])  # type: ignore[assignment]
        return scene

    # -- bodies (SPEC section 2) ----------------------------------------------------------------
    def body(self, name: str) -> BodySrc:
        kind, base = self.body_base[name]
        if kind == "class":
            if base is None:
                body = BodySrc(name, name, "class", None, (0.0, 0.0, 0.0), {"root": SegSrc(None, 0.0, [0.0] * 3)})
            else:
                b = self.body(base)
                body = BodySrc(name, name, "class", b.stature, b.root_at,
                               {n: SegSrc(s.parent, s.length, list(s.rest)) for n, s in b.segs.items()})
            self._apply(body, self.bodies[name], stated=set())
            return body
        assert base is not None
        b = self.body(base)
        body = BodySrc(name, b.class_name, "species", b.stature, b.root_at,
                       {n: SegSrc(s.parent, s.length, list(s.rest)) for n, s in b.segs.items()})
        factor = 1.0
        for st in self.bodies[name]:
            if st.words[0] == "stature":
                assert b.stature, "a species stature needs a class stature"
                factor = num(st.words[1], "length") / b.stature
                body.stature = num(st.words[1], "length")
            elif st.words[0] == "scale":
                factor = num(st.words[1], None)
        stated: set[str] = set()
        self._apply(body, self.bodies[name], stated)
        for n, s in body.segs.items():
            if n not in stated:
                s.length *= factor
        body.root_at = tuple(c * factor for c in body.root_at)  # type: ignore[assignment]
        return body

    def _apply(self, body: BodySrc, block: list[Stmt], stated: set[str]) -> None:
        for st in block:
            w = st.words
            if w[0] == "stature" and body.kind == "class":
                body.stature = num(w[1], "length")
            if w[0] not in ("segment", "root"):
                continue
            name, i = ("root", 1) if w[0] == "root" else (w[1], 2)
            seg = body.segs.setdefault(name, SegSrc(None, 0.0, [0.0] * 3))
            while i < len(w):
                word = w[i]
                if word == "parent":
                    seg.parent, i = w[i + 1], i + 2
                elif word == "length":
                    seg.length, i = num(w[i + 1], "length"), i + 2
                    stated.add(name)
                elif word == "radius":
                    i += 2
                elif word == "rest" and w[i + 1] == "at":
                    body.root_at = tuple(num(t, "length") for t in w[i + 2:i + 5])  # type: ignore[assignment]
                    i += 5
                elif word == "rest":
                    i += 1
                    while i < len(w) and w[i] in "xyz":
                        seg.rest["xyz".index(w[i])] = num(w[i + 1], "angle")
                        i += 2
                elif word == "limit":
                    i += 1
                    while i < len(w) and w[i] in "xyz":
                        i += 4
                elif word == "lock":
                    i += 6
                else:
                    raise AssertionError(f"test reader: unexpected `{word}` in {w}")

    # -- poses (SPEC section 3) -----------------------------------------------------------------
    def pose(self, name: str, body: BodySrc) -> tuple[dict[str, list[float]], tuple[float, float, float]]:
        angles = {n: list(s.rest) for n, s in body.segs.items()}
        root_at = body.root_at
        chain: list[PoseSrc] = []
        while name != "rest":
            chain.insert(0, self.poses[name])
            name = self.poses[name].base or "rest"
        for pose in chain:
            for w in pose.items:
                i = 1
                while i < len(w):
                    if w[i] == "at":
                        root_at = tuple(num(t, "length") for t in w[i + 1:i + 4])  # type: ignore[assignment]
                        i += 4
                    else:
                        angles[w[0]]["xyz".index(w[i])] = num(w[i + 1], "angle")
                        i += 2
        return angles, root_at


# ------------------------------------------------------------------------------------------------
# SPEC section 5, written out here: clockwise rotations, L = T Rz Ry Rx, W = W_parent L.
# ------------------------------------------------------------------------------------------------

def rot(axis: int, a: float) -> np.ndarray:
    """Clockwise looking from +axis toward the origin: the standard right-handed rotation by -a."""
    c, s = math.cos(-a), math.sin(-a)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def euler(angles: list[float] | tuple[float, ...]) -> np.ndarray:
    x, y, z = angles
    return rot(2, z) @ rot(1, y) @ rot(0, x)


def homog(r: np.ndarray | None = None, t: tuple[float, ...] | np.ndarray = (0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    if r is not None:
        m[:3, :3] = r
    m[:3, 3] = t
    return m


def quat_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """A unit quaternion (real w) as a rotation matrix acting on column vectors."""
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def angles_match(got: tuple[float, float, float], want: list[float], tol: float) -> bool:
    """Euler triples equal modulo 2 pi, allowing the one other triple with the same matrix."""
    alt = [want[0] + math.pi, math.pi - want[1], want[2] + math.pi]
    return any(all(abs(wrap(g - w)) < tol for g, w in zip(got, cand, strict=True)) for cand in (want, alt))


def decompose(m: np.ndarray) -> tuple[float, float, float]:
    """m = Rz(z) Ry(y) Rx(x) in the clockwise convention -> (x, y, z), y in [-pi/2, pi/2]."""
    # Standard ZYX angles of m are (-x, -y, -z).
    return (-math.atan2(m[2, 1], m[2, 2]), math.asin(max(-1.0, min(1.0, m[2, 0]))), -math.atan2(m[1, 0], m[0, 0]))


@dataclass
class Sample:
    """What the source says a figure does at one scene frame."""

    angles: dict[str, list[float]]
    root_at: tuple[float, float, float]
    play: int  # index into the figure's plays sorted by start, -1 when it has none
    t: float  # script time


class Reference:
    """A scene as the source says it: bodies, timing (SPEC 3 and 4) and kinematics (SPEC 5)."""

    def __init__(self, source: Source, scene: SceneSrc):
        self.source, self.scene = source, scene
        self.bodies = {f.name: source.body(f.base) for f in scene.figures}
        self.plays = {f.name: sorted(f.plays, key=lambda p: p[1]) for f in scene.figures}
        self.keys = {}
        for f in scene.figures:
            body = self.bodies[f.name]
            self.keys[f.name] = [[source.pose(pose, body) for pose, _ in source.scripts[s].keys]
                                 for s, _ in self.plays[f.name]]
        if scene.frames is not None:
            self.start, self.end = scene.frames
        else:  # SPEC is silent; the compiler runs to the end of the last play
            self.start, self.end = 0, max((start + math.ceil(source.scripts[s].key_frames()[-1] / self.rate(s))
                                           for f in scene.figures for s, start in f.plays), default=0)

    @property
    def frames(self) -> range:
        return range(self.start, self.end + 1)

    def rate(self, script: str) -> float:
        """Script frames per scene frame."""
        fps = self.source.scripts[script].fps
        return (fps if fps is not None else self.scene.fps) / self.scene.fps

    def sample(self, figure: FigureSrc, frame: int) -> Sample:
        body = self.bodies[figure.name]
        plays = self.plays[figure.name]
        if not plays:
            return Sample(*self.source.pose("rest", body), -1, 0.0)
        # Each play rules from its start until the next one starts; before the first, the first holds.
        n = max([i for i, (_, start) in enumerate(plays) if start <= frame], default=0)
        script, start = plays[n]
        t = (frame - start) * self.rate(script)
        kf = self.source.scripts[script].key_frames()
        keys = self.keys[figure.name][n]
        if t <= kf[0] or len(kf) == 1:
            angles, root_at = keys[0]
        elif t >= kf[-1]:
            angles, root_at = keys[-1]
        else:
            i = max(i for i in range(len(kf) - 1) if kf[i] <= t)
            u = (t - kf[i]) / (kf[i + 1] - kf[i])
            (a0, r0), (a1, r1) = keys[i], keys[i + 1]
            angles = {s: [p + u * (q - p) for p, q in zip(a0[s], a1[s], strict=True)] for s in a0}
            root_at = tuple(p + u * (q - p) for p, q in zip(r0, r1, strict=True))  # type: ignore[assignment]
        return Sample(angles, root_at, n, t)

    def placement(self, figure: FigureSrc) -> np.ndarray:
        return homog(None, figure.at) @ homog(rot(2, figure.facing))

    def world(self, figure: FigureSrc, frame: int) -> dict[str, np.ndarray]:
        """World transforms of every joint, keyed by USD joint path."""
        body = self.bodies[figure.name]
        sample = self.sample(figure, frame)
        out: dict[str, np.ndarray] = {}
        for path, seg, parent in body.joints():
            if parent is None:
                out[path] = self.placement(figure) @ homog(euler(sample.angles["root"]), sample.root_at)
            elif seg.endswith("_end") and seg not in body.segs:
                out[path] = out[parent] @ homog(None, (0.0, 0.0, body.segs[seg[:-4]].length))
            else:
                offset = body.segs[body.segs[seg].parent].length  # type: ignore[index]
                out[path] = out[parent] @ homog(euler(sample.angles[seg]), (0.0, 0.0, offset))
        return out


# ------------------------------------------------------------------------------------------------
# Reading USD back
# ------------------------------------------------------------------------------------------------

class SkelWorld:
    """UsdSkel's own evaluation of a figure's world joint transforms (UsdSkel.Cache, SkeletonQuery)."""

    def __init__(self, stage: Usd.Stage, figure_path: str):
        self.cache = UsdSkel.Cache()
        self.cache.Populate(UsdSkel.Root(stage.GetPrimAtPath(figure_path)), Usd.PrimDefaultPredicate)
        self.query = self.cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(f"{figure_path}/Skeleton")))
        assert self.query, f"UsdSkel cannot evaluate {figure_path}"
        self.order = [str(j) for j in self.query.GetJointOrder()]

    def at(self, frame: float) -> dict[str, np.ndarray]:
        """Column-vector world matrices by joint path at a time code."""
        mats = self.query.ComputeJointWorldTransforms(UsdGeom.XformCache(Usd.TimeCode(frame)))
        return {j: np.array(m).T for j, m in zip(self.order, mats, strict=True)}


def usd_world(stage: Usd.Stage, figure_path: str, frame: float) -> dict[str, np.ndarray]:
    return SkelWorld(stage, figure_path).at(frame)


def quats(attr: Usd.Attribute, frame: float) -> np.ndarray:
    """(J, 4) as w, x, y, z, read element by element so no numpy layout convention is assumed."""
    return np.array([(q.GetReal(), *q.GetImaginary()) for q in attr.Get(frame)])


@dataclass
class Compiled:
    src: Path
    source: Source
    ref: Reference
    outputs: dict[str, Path]  # suffix -> file


# Beyond the examples: one scene that reaches the corners they do not. A body in an included file,
# class inheritance adding a segment and overriding a length, a species scaled by stature with one
# length stated, root rest angles and translation, three-axis poses with root rotation and `at`, a
# pose extending another, a script without `fps` (the scene's), one at half the scene's rate, a
# single-key script, `key` without `then`, plays written out of order, a figure without plays, a
# scene starting at frame 5, a large root swing (quaternion sign continuity), a camera looking
# straight down, a camera with a viewbox.
SYNTHETIC = {
    "parts/arm.mar": """
class arm {
  stature 100cm
  root rest at 0cm 0cm 50cm rest z 10deg
  segment base   parent root  length 20cm rest x 15deg y 5deg
  segment upper  parent base  length 30cm rest y 20deg
  segment lower  parent upper length 25cm
  segment claw_a parent lower length 5cm  rest x 30deg
  segment claw_b parent lower length 5cm  rest x -30deg
}
""",
    "lab.mar": """
marionette 1
use "parts/arm.mar"

class long_arm : arm {
  segment lower length 40cm
  segment tip parent lower length 3cm
}
species small : long_arm { stature 80cm; segment upper length 30cm }

pose reach for arm {
  base  x 40deg y -10deg z 20deg
  upper y 60deg
  root  at 0.1m 0.2m 0.6m x 5deg z 30deg
}
pose grip : reach { claw_a x 10deg; claw_b x -10deg }
pose swing for arm { root z 300deg; upper z 90deg x -45deg }

script s1 for arm {
  key rest then 4
  key reach then 3
  key grip
}
script s2 for arm { fps 12; key grip then 2; key swing then 5; key rest }
script one for arm { key reach }

scene lab {
  fps 24
  frames 5..40
  figure a : small {
    at 1m 2m 0m
    facing 45deg
    play s2 from 30
    play s1 from 8
  }
  figure b : long_arm { at -1m 0m 0.5m; facing 200deg; play one from 0 }
  figure c : arm { }
  camera top { from 0m 0m 10m look at 0m 0m 0m }
  camera low { from 3m -4m 0.5m look at 1m 1m 1m; viewbox 0.5m 50m 1m }
}
""",
}

def compile_example(name: str, folder: Path) -> Path:
    """`examples/NAME.mar` (or, for "synthetic", SYNTHETIC written into `folder`) compiled to
    `folder/STEM.usda`: what the Blender and TinyUSDZ tests read."""
    if name == "synthetic":
        for rel, text in SYNTHETIC.items():
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).write_text(text.lstrip(), encoding="utf-8")
        src = folder / "lab.mar"
    else:
        src = ROOT / "examples" / f"{name}.mar"
    out = folder / f"{src.stem}.usda"
    assert cli_main(["compile", str(src), "-o", str(out)]) == 0, f"{src} did not compile"
    return out
SOURCES: list[Path | str] = [*EXAMPLES, "synthetic"]


@pytest.fixture(scope="module", params=SOURCES, ids=[p.stem if isinstance(p, Path) else p for p in SOURCES])
def compiled(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Compiled:
    if isinstance(request.param, Path):
        src: Path = request.param
        out = tmp_path_factory.mktemp(src.stem)
    else:
        out = tmp_path_factory.mktemp(request.param)
        for rel, text in SYNTHETIC.items():
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            (out / rel).write_text(text.lstrip(), encoding="utf-8")
        src = out / "lab.mar"
    outputs = {}
    for suffix in (".usda", ".usdc", ".usd"):
        path = out / f"{src.stem}{suffix}"
        assert cli_main(["compile", str(src), "-o", str(path)]) == 0, f"{src} did not compile"
        outputs[suffix] = path
    source = Source.load(src)
    assert len(source.scenes) == 1, "each source holds one scene (compiled without --scene)"
    return Compiled(src, source, Reference(source, source.scenes[0]), outputs)


def open_stage(c: Compiled, suffix: str = ".usda") -> Usd.Stage:
    stage = Usd.Stage.Open(str(c.outputs[suffix]))
    assert stage is not None
    return stage


# ------------------------------------------------------------------------------------------------
# 1. UsdSkel's world joint positions equal the independent forward kinematics, every frame and joint
# ------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_usdskel_world_positions_match_independent_fk(compiled: Compiled, suffix: str) -> None:
    stage = open_stage(compiled, suffix)
    ref, scene = compiled.ref, compiled.ref.scene
    checked = 0
    for fig in scene.figures:
        joints = [p for p, _, _ in ref.bodies[fig.name].joints()]
        skel = SkelWorld(stage, f"/{scene.name}/{fig.name}")
        for frame in ref.frames:
            got = skel.at(frame)
            want = ref.world(fig, frame)
            assert list(got) == joints
            for j in joints:
                err = np.abs(got[j][:3, 3] - want[j][:3, 3]).max()
                assert err < TOL, f"{fig.name} frame {frame} joint {j}: {got[j][:3, 3]} != {want[j][:3, 3]}"
                # Orientation too: the next joint's position depends on it, but check it directly.
                assert np.abs(got[j][:3, :3] - want[j][:3, :3]).max() < TOL, f"{fig.name} {frame} {j}"
                checked += 1
    assert checked == sum(len(ref.bodies[f.name].joints()) for f in scene.figures) * len(ref.frames)


@pytest.fixture(scope="module")
def example_stage(tmp_path_factory: pytest.TempPathFactory):
    """Open a named example compiled to .usda (for the hand-computed checks)."""
    out = tmp_path_factory.mktemp("hand")
    stages: dict[str, Usd.Stage] = {}

    def get(stem: str) -> Usd.Stage:
        if stem not in stages:
            src = ROOT / "examples" / f"{stem}.mar"
            if not src.exists():
                pytest.skip(f"examples/{stem}.mar is gone")
            assert cli_main(["compile", str(src), "-o", str(out / f"{stem}.usda")]) == 0
            stages[stem] = Usd.Stage.Open(str(out / f"{stem}.usda"))
        return stages[stem]

    return get


def test_hand_computed_rest_positions(example_stage) -> None:
    """Numbers worked out by hand from std/human.mar and the examples, not from any code."""
    stage = example_stage("wave")
    w = usd_world(stage, "/wave/alice", 0)  # frame 0 is the `rest` key; alice at the origin facing 0
    chain = "root/center_hip/left_hip/left_thigh/left_leg/left_foot"
    # hip: length 11.34cm at x 136deg from the hips at 94.0173cm; thigh x 44deg makes 180deg: straight
    # down by thigh 39.69cm + leg 39.85cm; the foot (y -90deg) points +X, 24.62cm.
    foot_end = (0.2462, 0.1134 * math.sin(math.radians(136)),
                0.940173 + 0.1134 * math.cos(math.radians(136)) - 0.3969 - 0.3985)
    assert np.allclose(w[f"{chain}/left_foot_end"][:3, 3], foot_end, atol=1e-6)
    assert np.allclose(w[f"{chain}/left_foot_end"][:3, 3], (0.2462, 0.0788, 0.0632), atol=1e-4)
    assert np.allclose(w[f"{chain.replace('left', 'right')}/right_foot_end"][:3, 3], (0.2462, -0.0788, 0.0632),
                       atol=1e-4)
    head_end = w["root/center_hip/spine_lumbar/spine_thoracic/neck/head/head_end"][:3, 3]
    assert np.allclose(head_end, (0, 0, 0.940173 + 0.142 + 0.2135 + 0.1137 + 0.2106), atol=1e-6)
    assert abs(head_end[2] - 1.62) < 1e-4  # a 162cm figure standing on z = 0
    # Wave key arm_up at frame 13 (then 12): left_forearm y -60deg is the standard rotation by +60deg
    # about y, quaternion (cos 30deg, 0, sin 30deg, 0); arm_up_more at 22 adds left_hand y 30deg.
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/wave/alice/Skeleton/Motion"))
    order = [str(j) for j in anim.GetJointsAttr().Get()]
    arm = "root/center_hip/spine_lumbar/spine_thoracic/left_clavicle/left_arm"
    q13 = quats(anim.GetRotationsAttr(), 13)[order.index(f"{arm}/left_forearm")]
    assert np.allclose(abs(q13), (math.cos(math.radians(30)), 0, math.sin(math.radians(30)), 0), atol=1e-6)
    assert q13[0] * q13[2] > 0
    q22 = quats(anim.GetRotationsAttr(), 22)[order.index(f"{arm}/left_forearm/left_hand")]
    assert np.allclose(q22 * np.sign(q22[0]), (math.cos(math.radians(15)), 0, -math.sin(math.radians(15)), 0),
                       atol=1e-6)


def test_hand_computed_duet_placement_resampling_and_plays(example_stage) -> None:
    stage = example_stage("duet")
    foot = "root/center_hip/left_hip/left_thigh/left_leg/left_foot/left_foot_end"
    rest_foot = np.array([0.2462, 0.1134 * math.sin(math.radians(136)),
                          0.940173 + 0.1134 * math.cos(math.radians(136)) - 0.3969 - 0.3985])
    # ada (female_50, 162cm) at 0 -1 0 facing -90deg: a left turn, so her forward +X becomes +Y.
    ada = usd_world(stage, "/duet/ada", 0)
    assert np.allclose(ada[foot][:3, 3], (-rest_foot[1], -1 + rest_foot[0], rest_foot[2]), atol=1e-6)
    # bo (male_50) is the class scaled by 175/162, root rest height included; facing 90deg: +X -> -Y.
    k = 175 / 162
    bo = usd_world(stage, "/duet/bo", 0)
    assert np.allclose(bo[foot][:3, 3], (k * rest_foot[1], 1 - k * rest_foot[0], k * rest_foot[2]), atol=1e-6)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/duet/bo/Skeleton/Motion"))
    order = [str(j) for j in anim.GetJointsAttr().Get()]
    # greet runs at 24fps in a 30fps scene: key `step` (script frame 10 + 6 = 16) falls at scene frame 20,
    # and its `root at 0m 0m 0.92m` is taken as written (not scaled by the species).
    assert np.allclose(anim.GetTranslationsAttr().Get(20)[0], (0, 0, 0.92), atol=1e-7)
    assert np.allclose(usd_world(stage, "/duet/bo", 20)["root"][:3, 3], (0, 1, 0.92), atol=1e-6)
    # Scene frame 15 is script frame 12: a third of the way from greet (right_forearm y -70deg, frame 10)
    # to step (right_forearm at rest, 0deg, frame 16), so y = -70 * 2/3 deg.
    fore = "root/center_hip/spine_lumbar/spine_thoracic/right_clavicle/right_arm/right_forearm"
    q = quats(anim.GetRotationsAttr(), 15)[order.index(fore)]
    half = math.radians(70 * 2 / 3) / 2
    assert np.allclose(q * np.sign(q[0]), (math.cos(half), 0, math.sin(half), 0), atol=1e-6)
    # Two plays: greet ends at scene frame 32.5 and holds its last key (rest) until bow starts at 50;
    # bow's keys fall at 50, 65, 85, 100, so frame 89 is 4/15 of the way from bow back to rest.
    lumbar = order.index("root/center_hip/spine_lumbar")
    for frame in (33, 40, 49, 50):
        assert np.allclose(abs(quats(anim.GetRotationsAttr(), frame)[lumbar]), (1, 0, 0, 0), atol=1e-7), frame
    q = quats(anim.GetRotationsAttr(), 89)[lumbar]
    half = math.radians(30 * 11 / 15) / 2
    assert np.allclose(q * np.sign(q[0]), (math.cos(half), 0, math.sin(half), 0), atol=1e-6)
    # ada's bow starts at 10: before that she holds its first key (rest); its `bow` key lands on 25.
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/duet/ada/Skeleton/Motion"))
    assert np.allclose(abs(quats(anim.GetRotationsAttr(), 9)[lumbar]), (1, 0, 0, 0), atol=1e-7)
    q = quats(anim.GetRotationsAttr(), 25)[lumbar]
    half = math.radians(30) / 2
    assert np.allclose(q * np.sign(q[0]), (math.cos(half), 0, math.sin(half), 0), atol=1e-6)


# ------------------------------------------------------------------------------------------------
# 2. Keys equal their poses, inbetweens are linear in angle, segment lengths stay constant
# ------------------------------------------------------------------------------------------------

def _anim(stage: Usd.Stage, scene: str, fig: str) -> tuple[UsdSkel.Animation, list[str]]:
    anim = UsdSkel.Animation(stage.GetPrimAtPath(f"/{scene}/{fig}/Skeleton/Motion"))
    return anim, [str(j) for j in anim.GetJointsAttr().Get()]


def test_key_frames_equal_their_poses(compiled: Compiled) -> None:
    stage = open_stage(compiled)
    ref, source, scene = compiled.ref, compiled.source, compiled.ref.scene
    keys_checked = 0
    for fig in scene.figures:
        body = ref.bodies[fig.name]
        anim, order = _anim(stage, scene.name, fig.name)
        for n, (script, start) in enumerate(ref.plays[fig.name]):
            for (pose, _), kf in zip(source.scripts[script].keys, source.scripts[script].key_frames(), strict=True):
                frame = start + kf / ref.rate(script)
                if abs(frame - round(frame)) > 1e-9 or round(frame) not in ref.frames:
                    continue  # the key falls between scene frames or outside the scene
                frame = round(frame)
                if ref.sample(fig, frame).play != n:
                    continue  # another play rules here
                angles, root_at = source.pose(pose, body)
                q = quats(anim.GetRotationsAttr(), frame)
                tr = np.array(anim.GetTranslationsAttr().Get(frame))
                assert np.allclose(tr[0], root_at, atol=1e-6), (fig.name, frame, pose)
                for path, seg, _ in body.joints():
                    if seg not in body.segs:
                        continue
                    m = quat_matrix(*q[order.index(path)])
                    want = angles[seg]
                    assert np.abs(m - euler(want)).max() < TOL, (fig.name, frame, pose, seg)
                    if abs(math.cos(want[1])) > 1e-2:  # away from gimbal lock the angles themselves are defined
                        got = decompose(m)
                        assert angles_match(got, want, 1e-5), (fig.name, frame, pose, seg, got, want)
                keys_checked += 1
    assert keys_checked >= 3, "too few keys land on scene frames to check"


def test_inbetweens_are_linear_in_angle(compiled: Compiled) -> None:
    """Where a joint moves in one axis between two keys, the angle read back from the quaternion
    lies on the straight line between the keys' values at every inbetween scene frame."""
    stage = open_stage(compiled)
    ref, scene = compiled.ref, compiled.ref.scene
    checked = 0
    for fig in scene.figures:
        body = ref.bodies[fig.name]
        anim, order = _anim(stage, scene.name, fig.name)
        rotations = {f: quats(anim.GetRotationsAttr(), f) for f in ref.frames}
        for n, (script, _) in enumerate(ref.plays[fig.name]):
            kf = ref.source.scripts[script].key_frames()
            keys = ref.keys[fig.name][n]
            for i in range(len(kf) - 1):
                frames = [f for f in ref.frames if (s := ref.sample(fig, f)).play == n and kf[i] < s.t < kf[i + 1]]
                if not frames:
                    continue
                for seg, a0 in keys[i][0].items():
                    a1 = keys[i + 1][0][seg]
                    moving = [k for k in range(3) if a0[k] != a1[k]]
                    if len(moving) != 1:
                        continue
                    k = moving[0]
                    x, y, z = a0
                    line = []
                    for f in frames:
                        m = quat_matrix(*rotations[f][order.index(_path(body, seg))])
                        # Strip the fixed axes to leave the pure rotation about axis k.
                        if k == 0:
                            pure = (rot(2, z) @ rot(1, y)).T @ m
                        elif k == 1:
                            pure = rot(2, z).T @ m @ rot(0, x).T
                        else:
                            pure = m @ (rot(1, y) @ rot(0, x)).T
                        assert abs(pure[k, k] - 1) < 1e-6, (fig.name, f, seg, "moves off its axis")
                        i1, i2 = (k + 1) % 3, (k + 2) % 3
                        angle = -math.atan2(pure[i2, i1], pure[i1, i1])
                        u = (ref.sample(fig, f).t - kf[i]) / (kf[i + 1] - kf[i])
                        want = a0[k] + u * (a1[k] - a0[k])
                        assert abs(wrap(angle - want)) < TOL, (fig.name, f, seg, "xyz"[k], angle, want)
                        line.append(want + wrap(angle - want))
                        checked += 1
                    # Consecutive inbetweens step by equal amounts (second differences vanish).
                    if len(line) >= 3:
                        assert np.abs(np.diff(line, 2)).max() < 2 * TOL, (fig.name, seg, line)
    assert checked > 0, "no single-axis inbetween to check"


def _path(body: BodySrc, seg: str) -> str:
    return next(p for p, s, _ in body.joints() if s == seg)


def test_segment_lengths_stay_constant(compiled: Compiled) -> None:
    stage = open_stage(compiled)
    ref, scene = compiled.ref, compiled.ref.scene
    for fig in scene.figures:
        body = ref.bodies[fig.name]
        joints = body.joints()
        skel = SkelWorld(stage, f"/{scene.name}/{fig.name}")
        for frame in ref.frames:
            w = skel.at(frame)
            for path, seg, parent in joints:
                if parent is None:
                    continue
                parent_seg = seg[:-4] if seg not in body.segs else body.segs[seg].parent
                dist = np.linalg.norm(w[path][:3, 3] - w[parent][:3, 3])
                assert abs(dist - body.segs[parent_seg].length) < TOL, (fig.name, frame, path, dist)  # type: ignore[index]


# ------------------------------------------------------------------------------------------------
# 3. The USD validators report no errors
# ------------------------------------------------------------------------------------------------

# Warnings count too. Every validator that loads here is about something a consumer relies on
# (stage metadata, skel binding, attribute types, composition); a warning from one of them means
# some tool will read the file differently from what we meant, which is what these tests exist to
# rule out. Today there are none. If a future pxr release adds a warning that is benign for this
# layout, name its validator here with the reason rather than ignoring warnings wholesale.
ALLOWED_WARNINGS: dict[str, str] = {}


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_usd_validation_reports_no_errors(compiled: Compiled, suffix: str) -> None:
    stage = open_stage(compiled, suffix)
    reg = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(reg.GetOrLoadAllValidators())
    found = ctx.Validate(stage)

    def name(e: UsdValidation.ValidationError) -> str:
        v = e.GetValidator()
        return v.GetMetadata().name if v is not None else e.GetName()

    report = "\n".join(f"{e.GetType()} {name(e)}: {e.GetMessage()}" for e in found)
    errors = [e for e in found if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert not errors, report
    warnings = [e for e in found if e.GetType() == UsdValidation.ValidationErrorType.Warn
                and name(e) not in ALLOWED_WARNINGS]
    assert not warnings, report


def test_usd_validation_is_not_vacuous(compiled: Compiled, tmp_path: Path) -> None:
    """A control: the same validators do flag a damaged copy of the output (no defaultPrim, and the
    Skeleton's animation source without SkelBindingAPI)."""
    layer = Sdf.Layer.CreateNew(str(tmp_path / "damaged.usda"))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(compiled.outputs[".usda"])))
    layer.ClearDefaultPrim()
    fig = compiled.ref.scene.figures[0]
    layer.GetPrimAtPath(f"/{compiled.ref.scene.name}/{fig.name}/Skeleton").ClearInfo("apiSchemas")
    stage = Usd.Stage.Open(layer)
    ctx = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators())
    names = {e.GetName() for e in ctx.Validate(stage) if e.GetType() == UsdValidation.ValidationErrorType.Error}
    assert "MissingDefaultPrim" in names
    assert len(names) >= 2, names


# ------------------------------------------------------------------------------------------------
# 4. Byte-identical .usda across separate processes
# ------------------------------------------------------------------------------------------------

def test_two_compiles_are_byte_identical(compiled: Compiled, tmp_path: Path) -> None:
    """Two separate processes (run side by side), each writing its own file, give the same bytes."""
    procs, outs = [], []
    for n in range(2):
        folder = tmp_path / f"run{n}"
        folder.mkdir()
        out = folder / f"{compiled.src.stem}.usda"
        cmd = [sys.executable, "-m", "marionette_lang", "compile", str(compiled.src), "-o", str(out)]
        procs.append(subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
        outs.append(out)
    for proc in procs:
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
    first, second = (o.read_bytes() for o in outs)
    assert first == second
    assert first == compiled.outputs[".usda"].read_bytes(), "the in-process compile differs from the CLI's"


# ------------------------------------------------------------------------------------------------
# 5. The layout of SPEC section 6
# ------------------------------------------------------------------------------------------------

def test_stage_metadata(compiled: Compiled) -> None:
    stage = open_stage(compiled)
    ref = compiled.ref
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == ref.scene.fps
    layer = stage.GetRootLayer()
    assert layer.HasTimeCodesPerSecond() and layer.HasFramesPerSecond()
    assert stage.GetStartTimeCode() == ref.start and stage.GetEndTimeCode() == ref.end
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path(f"/{ref.scene.name}")


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
def test_prims_joints_and_samples(compiled: Compiled, suffix: str) -> None:
    stage = open_stage(compiled, suffix)
    ref, scene = compiled.ref, compiled.ref.scene
    top = stage.GetPrimAtPath(f"/{scene.name}")
    assert top.GetTypeName() == "Xform" and top.IsA(UsdGeom.Xform)
    # Figures then cameras, in source order; nothing else.
    assert [c.GetName() for c in top.GetChildren()] == [f.name for f in scene.figures] + [c.name for c in scene.cameras]
    frames = [float(f) for f in ref.frames]
    for fig in scene.figures:
        body = ref.bodies[fig.name]
        prim = stage.GetPrimAtPath(f"/{scene.name}/{fig.name}")
        assert prim.GetTypeName() == "SkelRoot" and UsdSkel.Root(prim)
        assert prim.GetCustomDataByKey("marionette:class") == body.class_name
        assert prim.GetCustomDataByKey("marionette:species") == (body.name if body.kind == "species" else "")
        xf = np.array(UsdGeom.Xformable(prim).GetLocalTransformation(Usd.TimeCode.Default())).T
        assert np.allclose(xf, ref.placement(fig), atol=1e-12), "the SkelRoot's xform is the placement"
        skel_prim = stage.GetPrimAtPath(f"/{scene.name}/{fig.name}/Skeleton")
        assert skel_prim.GetTypeName() == "Skeleton"
        skel = UsdSkel.Skeleton(skel_prim)
        motion = stage.GetPrimAtPath(f"/{scene.name}/{fig.name}/Skeleton/Motion")
        assert motion.GetTypeName() == "SkelAnimation"
        binding = UsdSkel.BindingAPI(skel_prim)
        assert skel_prim.HasAPI(UsdSkel.BindingAPI)
        assert binding.GetAnimationSourceRel().GetTargets() == [motion.GetPath()]
        assert UsdSkel.BindingAPI(skel_prim).GetInheritedAnimationSource().GetPath() == motion.GetPath()

        joints = body.joints()
        paths = [p for p, _, _ in joints]
        assert [str(j) for j in skel.GetJointsAttr().Get()] == paths
        if body.class_name == "human":  # spelled out once, from std/human.mar's declaration order
            assert paths[:3] == ["root", "root/center_hip", "root/center_hip/left_hip"]
            assert paths[-1] == "root/center_hip/spine_lumbar/spine_thoracic/neck/head/head_end"
        anim = UsdSkel.Animation(motion)
        assert [str(j) for j in anim.GetJointsAttr().Get()] == paths

        # Rest and bind transforms: the rest pose's local transforms and their concatenation.
        rest_angles, rest_root = ref.source.pose("rest", body)
        rest_local, bind = [], {}
        for path, seg, parent in joints:
            if parent is None:
                local = homog(euler(rest_angles["root"]), rest_root)
            elif seg not in body.segs:
                local = homog(None, (0.0, 0.0, body.segs[seg[:-4]].length))
            else:
                local = homog(euler(rest_angles[seg]), (0.0, 0.0, body.segs[body.segs[seg].parent].length))  # type: ignore[index]
            rest_local.append(local)
            bind[path] = local if parent is None else bind[parent] @ local
        got_rest = np.array(skel.GetRestTransformsAttr().Get()).transpose(0, 2, 1)
        got_bind = np.array(skel.GetBindTransformsAttr().Get()).transpose(0, 2, 1)
        assert np.allclose(got_rest, rest_local, atol=1e-9)
        assert np.allclose(got_bind, [bind[p] for p in paths], atol=1e-9)

        # translations, rotations, scales: every frame of the scene, one value per joint.
        for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
            assert attr.GetTimeSamples() == frames, attr.GetName()
        ends = [i for i, (_, seg, _) in enumerate(joints) if seg not in body.segs]
        assert len(ends) == sum(1 for s in body.segs if not body.children(s))
        previous: np.ndarray | None = None
        for f in frames:
            tr = np.array(anim.GetTranslationsAttr().Get(f))
            q = quats(anim.GetRotationsAttr(), f)
            sc = np.array(anim.GetScalesAttr().Get(f), dtype=np.float64)
            assert tr.shape == (len(paths), 3) and q.shape == (len(paths), 4) and sc.shape == (len(paths), 3)
            assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6), "rotations must be unit quaternions"
            assert np.all(sc == 1.0)
            for i in ends:  # end joints sit at (0, 0, length) of their leaf and do not rotate
                leaf = joints[i][1][:-4]
                assert np.allclose(tr[i], (0, 0, body.segs[leaf].length), atol=1e-7), (paths[i], f)
                assert np.allclose(np.abs(q[i]), (1, 0, 0, 0), atol=1e-7)
            for i, (_, seg, parent) in enumerate(joints):
                if parent is not None and seg in body.segs:
                    assert np.allclose(tr[i], (0, 0, body.segs[body.segs[seg].parent].length), atol=1e-7)  # type: ignore[index]
            # Consecutive samples in one hemisphere: consumers that interpolate between time
            # samples (UsdSkel at fractional times) then take the short way round.
            if previous is not None:
                assert np.all(np.sum(q * previous, axis=1) >= 0), f"{fig.name}: quaternion sign flip at {f}"
            previous = q

    for cam in scene.cameras:
        prim = stage.GetPrimAtPath(f"/{scene.name}/{cam.name}")
        assert prim.GetTypeName() == "Camera" and prim.IsA(UsdGeom.Camera)


def test_binary_outputs_are_crate(compiled: Compiled) -> None:
    for suffix in (".usdc", ".usd"):
        with open(compiled.outputs[suffix], "rb") as fh:
            assert fh.read(8) == b"PXR-USDC", suffix
    assert compiled.outputs[".usda"].read_bytes().startswith(b"#usda 1.0")


# ------------------------------------------------------------------------------------------------
# 6. The writer's self-check catches what the validators do not: array sizes
# ------------------------------------------------------------------------------------------------

def _scene_and_file(tmp_path: Path, suffix: str):
    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.usd.writer import scene_arrays, write_scene

    src = EXAMPLES[0]
    diags = Diagnostics()
    program = compile_path(src, diags)
    assert program is not None
    scene = program.scene(program.root_scenes[0])
    out = tmp_path / f"good{suffix}"
    write_scene(scene, out)
    return scene, scene_arrays(scene), out


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
@pytest.mark.parametrize("attr", ["translations", "rotations", "scales"])
def test_selfcheck_catches_a_wrong_sized_array(tmp_path: Path, suffix: str, attr: str) -> None:
    from marionette_lang.usd.selfcheck import SelfCheckError, check_layer

    scene, arrays, good = _scene_and_file(tmp_path, suffix)
    check_layer(good, scene, arrays)  # the real output passes

    fig = scene.figures[0]
    path = Sdf.Path(f"/{scene.name}/{fig.name}/Skeleton/Motion.{attr}")
    bad = tmp_path / f"bad{suffix}"
    layer = Sdf.Layer.CreateNew(str(bad))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(good)))
    frame = float(scene.start + scene.frame_count // 2)
    value = layer.QueryTimeSample(path, frame)
    short = type(value)(list(value)[:-1])  # one joint fewer, same element type
    assert len(short) == len(value) - 1
    layer.SetTimeSample(path, frame, short)
    assert layer.Save()
    assert len(Sdf.Layer.OpenAsAnonymous(str(bad)).QueryTimeSample(path, frame)) == len(value) - 1
    with pytest.raises(SelfCheckError, match="wrong number of joints"):
        check_layer(bad, scene, arrays)


def test_selfcheck_catches_missing_samples_and_joints(tmp_path: Path) -> None:
    from marionette_lang.usd.selfcheck import SelfCheckError, check_layer

    scene, arrays, good = _scene_and_file(tmp_path, ".usda")
    fig = scene.figures[0]
    motion = f"/{scene.name}/{fig.name}/Skeleton/Motion"

    missing = tmp_path / "missing.usda"
    layer = Sdf.Layer.CreateNew(str(missing))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(good)))
    layer.EraseTimeSample(Sdf.Path(f"{motion}.rotations"), float(scene.end))
    assert layer.Save()
    with pytest.raises(SelfCheckError, match="time samples"):
        check_layer(missing, scene, arrays)

    joints = tmp_path / "joints.usda"
    layer = Sdf.Layer.CreateNew(str(joints))
    layer.TransferContent(Sdf.Layer.FindOrOpen(str(good)))
    spec = layer.GetAttributeAtPath(Sdf.Path(f"{motion}.joints"))
    spec.default = Vt.TokenArray(list(spec.default)[:-1])
    assert layer.Save()
    with pytest.raises(SelfCheckError, match="joints"):
        check_layer(joints, scene, arrays)


# ------------------------------------------------------------------------------------------------
# 7. Cameras: the eye where the source puts it, -Z toward the target
# ------------------------------------------------------------------------------------------------

def test_cameras_look_from_eye_to_target(compiled: Compiled) -> None:
    stage = open_stage(compiled)
    scene = compiled.ref.scene
    for cam in scene.cameras:
        prim = stage.GetPrimAtPath(f"/{scene.name}/{cam.name}")
        m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())).T
        eye, target = np.array(cam.eye), np.array(cam.target)
        view = (target - eye) / np.linalg.norm(target - eye)
        assert np.allclose(m[:3, 3], eye, atol=1e-9), cam.name
        assert np.allclose(-m[:3, 2], view, atol=1e-9), f"{cam.name}: -Z does not point at the target"
        r = m[:3, :3]
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-9) and np.linalg.det(r) > 0, "a rigid transform"
        if abs(view[2]) < 0.999:  # not looking straight up or down: upright, no roll
            assert abs(r[2, 0]) < 1e-9, f"{cam.name}: the camera's x axis should be horizontal"
            assert r[2, 1] > 0, f"{cam.name}: the camera is upside down"
        # USD's own camera evaluation agrees.
        frustum = UsdGeom.Camera(prim).GetCamera(Usd.TimeCode.Default()).frustum
        assert np.allclose(frustum.position, eye, atol=1e-9)
        assert np.allclose(frustum.ComputeViewDirection(), view, atol=1e-9)
        up = np.array(frustum.ComputeUpVector())
        assert abs(up @ view) < 1e-9


def test_camera_lens_in_tenths_of_a_unit_and_viewbox(compiled: Compiled) -> None:
    """SPEC section 6: a 50 mm lens, written in USD's tenths of a scene unit; the field of view
    and clipping are the source's viewbox, at the renders' 4:3."""
    stage = open_stage(compiled)
    mm = 100.0 * UsdGeom.GetStageMetersPerUnit(stage)  # millimetres per tenth of a scene unit
    for cam in compiled.ref.scene.cameras:
        near, far, size = cam.viewbox
        gf = UsdGeom.Camera(stage.GetPrimAtPath(f"/{compiled.ref.scene.name}/{cam.name}")).GetCamera(
            Usd.TimeCode.Default())
        assert math.isclose(gf.focalLength * mm, 50.0, rel_tol=1e-6), f"{cam.name}: a {gf.focalLength * mm} mm lens"
        assert math.isclose(gf.verticalAperture * mm, 50.0 * size / near, rel_tol=1e-6)
        vertical = math.degrees(2.0 * math.atan(size / 2.0 / near))
        assert math.isclose(gf.GetFieldOfView(Gf.Camera.FOVVertical), vertical, rel_tol=1e-6), cam.name
        assert math.isclose(gf.aspectRatio, 4.0 / 3.0, rel_tol=1e-6)
        assert math.isclose(gf.clippingRange.min, near, rel_tol=1e-6)
        assert math.isclose(gf.clippingRange.max, far, rel_tol=1e-6)


def test_hand_computed_globe_camera(example_stage) -> None:
    stage = example_stage("wave")
    # globe lon 30deg lat 15deg radius 4m
    eye = 4 * np.array([math.cos(math.radians(15)) * math.cos(math.radians(30)),
                        math.cos(math.radians(15)) * math.sin(math.radians(30)), math.sin(math.radians(15))])
    assert np.allclose(eye, (3.3461, 1.9319, 1.0353), atol=1e-4)
    frustum = UsdGeom.Camera(stage.GetPrimAtPath("/wave/main")).GetCamera(Usd.TimeCode.Default()).frustum
    assert np.allclose(frustum.position, eye, atol=1e-9)
    assert np.allclose(frustum.ComputeViewDirection(), -eye / 4, atol=1e-9)


# ------------------------------------------------------------------------------------------------
# The compiler's IR agrees with this file's reading of the source
# ------------------------------------------------------------------------------------------------

def test_compiler_ir_matches_source_reading(compiled: Compiled) -> None:
    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics

    program = compile_path(compiled.src, Diagnostics())
    assert program is not None
    ref = compiled.ref
    ir = program.scene(ref.scene.name)
    assert (ir.fps, ir.start, ir.end) == (ref.scene.fps, ref.start, ref.end)
    assert [f.name for f in ir.figures] == [f.name for f in ref.scene.figures]
    for fig_ir, fig in zip(ir.figures, ref.scene.figures, strict=True):
        body = ref.bodies[fig.name]
        assert np.allclose(fig_ir.at, fig.at) and math.isclose(fig_ir.facing, fig.facing)
        assert [s.name for s in fig_ir.body.segments] == [p.rsplit("/", 1)[-1] for p, s, _ in body.joints()
                                                           if s in body.segs]
        for seg in fig_ir.body.segments:
            src = body.segs[seg.name]
            parent = fig_ir.body.segments[seg.parent].name if seg.parent >= 0 else None
            assert parent == src.parent, seg.name
            assert math.isclose(seg.length, src.length, abs_tol=1e-12), seg.name
            assert np.allclose(seg.rest, src.rest, atol=1e-12), seg.name
        assert np.allclose(fig_ir.body.root_at, body.root_at, atol=1e-12)
        assert [(c.script, c.start) for c in fig_ir.clips] == ref.plays[fig.name]
        for n, clip in enumerate(fig_ir.clips):
            assert list(clip.key_frames) == ref.source.scripts[clip.script].key_frames()
            assert math.isclose(clip.rate, ref.rate(clip.script))
            for key, (angles, root_at) in zip(clip.keys, ref.keys[fig.name][n], strict=True):
                assert np.allclose(key.root_at, root_at, atol=1e-12)
                assert np.allclose(key.angles, [angles[s.name] for s in fig_ir.body.segments], atol=1e-12)
    assert len(ir.cameras) == len(ref.scene.cameras)
    for cam_ir, cam in zip(ir.cameras, ref.scene.cameras, strict=True):
        assert cam_ir.name == cam.name
        assert np.allclose(cam_ir.eye, cam.eye, atol=1e-12) and np.allclose(cam_ir.target, cam.target, atol=1e-12)
