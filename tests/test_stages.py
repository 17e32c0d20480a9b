"""Per-stage fixtures (issue 12, item 8), in the style of sqlglot's fixture files.

tests/fixtures/<stage>/NAME.mar is an input; NAME.txt beside it is what that stage alone makes of
it: a readable dump of the IR the stage produces and every diagnostic of the run, spans as
line:col. Each test loads the source, builds the symbol table and runs only the stages up to
the one tested (bodies; poses; scripts; scenes), never `cli.main` nor `compiler.compile_file`
(which runs them all), so a stage is tested on its own. `MARIONETTE_UPDATE_FIXTURES=1` rewrites
the expected files; read the diff before keeping it.

A line `# fixture: clamp` in an input runs its stages with `--clamp`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest

from marionette_lang.compiler.bodies import Bodies
from marionette_lang.compiler.declarations import collect
from marionette_lang.compiler.poses import Poses
from marionette_lang.compiler.scenes import Scenes
from marionette_lang.compiler.scripts import DEFAULT_FPS
from marionette_lang.compiler.source import load
from marionette_lang.compiler.table import Table
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import (
    AXES,
    Body,
    Camera,
    Clip,
    CloudStyle,
    Figure,
    Layer,
    Light,
    PoseValues,
    Scene,
    StickStyle,
)

FIXTURES = Path(__file__).parent / "fixtures"
STAGES = ("bodies", "poses", "scripts", "scenes")
UPDATE = os.environ.get("MARIONETTE_UPDATE_FIXTURES") == "1"


# -- how values are written --------------------------------------------------------------------------------
def _num(v: float) -> str:
    return f"{0.0 if abs(v) < 1e-12 else v:.6g}"


def metres(v: float) -> str:
    return _num(v) + "m"


def degrees(v: float) -> str:
    return _num(math.degrees(v)) + "deg"


def vec(values: Iterable[float], unit: Callable[[float], str] = metres) -> str:
    return " ".join(unit(v) for v in values)


class Dump:
    """Lines of one fixture's result; spans in the fixture itself are `line:col`, elsewhere `file:line:col`."""

    def __init__(self, source: Path):
        self.source = source
        self.lines: list[str] = []

    def at(self, span: Span | None) -> str:
        if span is None:
            return "-"
        where = f"{span.line}:{span.col}"
        return where if Path(span.path).name == self.source.name else f"{Path(span.path).name}:{where}"

    def add(self, line: str = "") -> None:
        self.lines.append(line.rstrip())

    def diagnostics(self, diags: Diagnostics) -> None:
        self.add()
        self.add("diagnostics:" if diags.items else "diagnostics: none")
        for d in diags.items:
            self.add(f"  {self.at(d.span)} {d.severity}[{d.code}]: {d.message}")
            for where, note in d.related:
                self.add(f"    note: {self.at(where)} {note}")
            if d.hint:
                self.add(f"    hint: {d.hint}")

    def text(self) -> str:
        return "\n".join(self.lines) + "\n"

    # -- IR -----------------------------------------------------------------------------------------
    def body(self, body: Body) -> None:
        head = [f"lineage {' > '.join(body.lineage)}"]
        if body.stature is not None:
            head.append(f"stature {metres(body.stature)}")
        head.append(f"root at {vec(body.root_at)}")
        kind = "class" if body.kind == "class" else f"species of {body.class_name}"
        self.add(f"{kind} {body.name} ({'; '.join(head)}) {self.at(body.span)}")
        width = max(len(s.name) for s in body.segments)
        for i, s in enumerate(body.segments):
            parent = body.segments[s.parent].name if s.parent >= 0 else "-"
            parts = [f"{i:>2} {s.name:<{width}}", f"parent {parent:<{width}}", f"length {metres(s.length):<8}",
                     f"radius {metres(s.radius):<8}", f"rest {vec(s.rest, degrees)}"]
            limits = [f"{AXES[a]} {degrees(lim[0])}..{degrees(lim[1])}" for a, lim in enumerate(s.limits)
                      if lim is not None]
            if limits:
                parts.append("limit " + " ".join(limits))
            if s.lock is not None:
                lk = s.lock
                parts.append(f"lock {AXES[lk.axis]} unless {AXES[lk.cond_axis]} > {degrees(lk.threshold)}")
            self.add("  " + "  ".join(parts) + f"  {self.at(s.span)}")

    def pose_values(self, values: PoseValues, body: Body, indent: str) -> None:
        width = max(len(s.name) for s in body.segments)
        for s, angles in zip(body.segments, values.angles, strict=True):
            same = all(abs(a - r) < 1e-12 for a, r in zip(angles, s.rest, strict=True))
            self.add(f"{indent}{s.name:<{width}}  {vec(angles, degrees)}" + ("  (rest)" if same else ""))
        self.add(f"{indent}root at {vec(values.root_at)}")

    def clip(self, clip: Clip, body: Body) -> None:
        self.add(f"  rate {_num(clip.rate)} script frames per scene frame; interpolate {clip.interpolate}; "
                 f"length {_num(clip.length)} script frames" + ("" if clip.eases else "; no eases (all linear)"))
        for n, (frame, key) in enumerate(zip(clip.key_frames, clip.keys, strict=True)):
            self.add(f"  key {n} at frame {frame}" + (f", ease {clip.eases[n]}" if clip.eases else ""))
            self.pose_values(key, body, "    ")
        for t in clip.tracks:
            points = ", ".join(f"{_num(f)} {degrees(v)} {e}" for f, v, e in zip(t.frames, t.values, t.eases,
                                                                                  strict=True))
            self.add(f"  track {body.segments[t.segment].name} {AXES[t.axis]}: {points}  {self.at(t.span)}")

    def scene(self, scene: Scene) -> None:
        self.add(f"scene {scene.name}: fps {_num(scene.fps)}, frames {scene.start}..{scene.end} "
                 f"({scene.frame_count} frames)  {self.at(scene.span)}")
        for f in scene.figures:
            self.figure(f)
        for c in scene.cameras:
            self.camera(c)

    def figure(self, f: Figure) -> None:
        body = f.body
        kind = "class" if body.kind == "class" else f"species of {body.class_name}"
        self.add(f"  figure {f.name}: {body.name} ({kind}), at {vec(f.at)}, facing {degrees(f.facing)}  "
                 f"{self.at(f.span)}")
        styles = [f"default {f.styles.default}"]
        for name, style, default in (("cloud", f.styles.cloud, CloudStyle()), ("stick", f.styles.stick, StickStyle()),
                                     ("light", f.styles.light, Light())):
            changed = [k if v is True else f"{k} {vec(v, _num) if isinstance(v, tuple) else _num(v)}"
                       for k, v in vars(style).items() if v != getattr(default, k)]
            if changed:
                styles.append(f"{name} " + " ".join(changed))
        self.add("    styles: " + "; ".join(styles))
        for c in f.clips:
            if isinstance(c, Clip):
                self.add(f"    play {c.script} from {c.start}: rate {_num(c.rate)}, keys at {list(c.key_frames)}, "
                         f"interpolate {c.interpolate}, length {_num(c.length)}  {self.at(c.span)}")
            else:
                self.add(f"    {c.name} from {c.start}: {len(c.angles)} samples, rate {_num(c.rate)}  "
                         f"{self.at(c.span)}")
            self.layer(c.layer, body)

    def layer(self, layer: Layer, body: Body) -> None:
        """What a source drives and how it is mixed (issue 16)."""
        names = body.names if layer.segments is None else [body.names[i] for i in layer.segments]
        parts = [f"drives {', '.join(names) or 'nothing'}"]
        parts += ["add" if layer.add else "replace", f"weight {_num(layer.weight)}", f"blend {layer.blend}"]
        self.add("      layer: " + "; ".join(parts) + (f"  {self.at(layer.span)}" if layer.span else ""))

    def camera(self, c: Camera) -> None:
        framing = "".join(f", {what} {who}" for what, who in (("origin", c.origin), ("aim", c.aim),
                                                               ("follow", c.follow)) if who is not None)
        framing += ", frame all" if c.frame_all else ""
        self.add(f"  camera {c.name}: eye {vec(c.eye)}, target {vec(c.target)}, near {metres(c.near)}, "
                 f"far {metres(c.far)}, size {metres(c.size)}{framing}  {self.at(c.span)}")


# -- the stages, run on their own ---------------------------------------------------------------------------
def front(path: Path, diags: Diagnostics) -> Table:
    """Source loading and the symbol table: what every stage starts from."""
    return collect(load(path, diags), diags)


def clamp_of(path: Path) -> bool:
    return "# fixture: clamp" in path.read_text(encoding="utf-8")


def run_bodies(path: Path) -> str:
    diags, out = Diagnostics(), Dump(path)
    bodies = Bodies(front(path, diags), diags)
    for body in bodies.all():
        out.body(body)
    out.diagnostics(diags)
    return out.text()


def run_poses(path: Path) -> str:
    """Each pose resolved on its class and on every class and species deriving from it."""
    diags, out = Diagnostics(), Dump(path)
    table = front(path, diags)
    bodies = Bodies(table, diags)
    poses = Poses(table, bodies, diags, clamp_of(path))
    every = bodies.all()
    for name in table.pose:
        decl = poses.decl(name)
        if decl is None:
            out.add(f"pose {name}: not resolved")
            continue
        named = []
        for entries in decl.chain:
            for e in entries:
                axes = "".join(AXES[int(e.angles[n])] for n in range(0, len(e.angles), 3))
                named.append(" ".join(w for w in (e.segment, axes, "at" if e.at is not None else "") if w))
        out.add(f"pose {name} for {decl.target} (chain of {len(decl.chain)}; names {', '.join(named) or '-'}) "
                f"{out.at(decl.span)}")
        for body in every:
            if decl.target in body.lineage:
                values = poses.values(name, body)
                out.add(f"  on {body.name}:" + ("" if values is not None else " not resolved"))
                if values is not None:
                    out.pose_values(values, body, "    ")
    out.diagnostics(diags)
    return out.text()


def run_scripts(path: Path) -> str:
    """Each script resolved on its own class at the default scene rate, as a play from frame 0."""
    diags, out = Diagnostics(), Dump(path)
    table = front(path, diags)
    bodies = Bodies(table, diags)
    poses = Poses(table, bodies, diags, clamp_of(path))
    scripts = Scenes(table, bodies, poses, diags, clamp=clamp_of(path)).scripts  # no scene is compiled
    for decl in table.script.values():
        target = scripts.target(decl)
        body = bodies.get(target) if target is not None else None
        clip = scripts.clip(decl, body, 0, DEFAULT_FPS, decl.span) if body is not None else None
        out.add(f"script {decl.name} for {target or '(an unknown class)'} {out.at(decl.span)}"
                + ("" if clip else ": not resolved"))
        if clip is not None and body is not None:
            out.clip(clip, body)
    out.diagnostics(diags)
    return out.text()


def run_scenes(path: Path) -> str:
    diags, out = Diagnostics(), Dump(path)
    table = front(path, diags)
    bodies = Bodies(table, diags)
    poses = Poses(table, bodies, diags, clamp_of(path))
    scenes = Scenes(table, bodies, poses, diags, clamp=clamp_of(path))
    for name, decl in table.scene.items():
        scene = scenes.scene(decl)
        if scene is None:
            out.add(f"scene {name}: not compiled")
        else:
            out.scene(scene)
    out.diagnostics(diags)
    return out.text()


RUN = {"bodies": run_bodies, "poses": run_poses, "scripts": run_scripts, "scenes": run_scenes}
CASES = [(stage, p) for stage in STAGES for p in sorted((FIXTURES / stage).glob("*.mar"))]


@pytest.mark.parametrize(("stage", "source"), CASES, ids=[f"{s}/{p.stem}" for s, p in CASES])
def test_stage_fixture(stage: str, source: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(source.parent)  # paths in messages read as the file's name
    monkeypatch.delenv("MARIONETTE_MAX_POINTS", raising=False)  # the default cap on a cloud's points
    got = RUN[stage](source)
    expected = source.with_suffix(".txt")
    if UPDATE:
        expected.write_text(got, encoding="utf-8")
    assert expected.exists(), f"{expected} is missing: run with MARIONETTE_UPDATE_FIXTURES=1 and read it"
    assert got == expected.read_text(encoding="utf-8")


@pytest.mark.parametrize("stage", STAGES)
def test_each_stage_has_its_fixtures(stage: str) -> None:
    """4 to 8 inputs a stage, each with its expected text and no expected text without its input."""
    inputs = {p.stem for p in (FIXTURES / stage).glob("*.mar")}
    outputs = {p.stem for p in (FIXTURES / stage).glob("*.txt")}
    assert 4 <= len(inputs) <= 8, sorted(inputs)
    assert inputs == outputs, f"inputs without expected text: {sorted(inputs - outputs)}; " \
                              f"expected text without input: {sorted(outputs - inputs)}"
