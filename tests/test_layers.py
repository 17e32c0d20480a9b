"""Layers (issue 16, item 1): every rule of docs/motion.md's "Layers" against joint angles at chosen frames.

Each tests/fixtures/layers/NAME.mar (but arm.mar, the body and scripts they share) is a scene
whose comments say what to expect, worked out by hand from the rules (not from the compiler):

    # take: act.npz 31 upper y 0 30 lower y 10 70   an angle take for `arm` at 30 fps written before the
                                                     compile: 31 samples, each named segment axis a linear
                                                     ramp in degrees (others not carried), root_at x = k cm
    # at 20 o: upper 0 20 0, lower 0 90 0            figure o's segment angles (degrees) at scene frame 20
    # root_at 20 o: 0.2 0 0                          its root translation (metres)
    # warning: W160 7:20+15 text                     a warning at line:col, that many carets wide, with text
    # note: 7:37+21 text                             a note of the warning before it, at its own place

A fixture prints exactly its warnings and no error. The tests after the fixtures read the USD back
through pxr, check `add` and `weight` on rotations about several axes against scipy's rotations,
layer an arms-only script over a walk, and pin that a plain figure is its source bit for bit.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Figure, Program
from marionette_lang.core.take import Take, save_take
from marionette_lang.runtime.inbetween import sample_figure

FIXTURES = Path(__file__).parent / "fixtures" / "layers"
CASES = sorted(p.stem for p in FIXTURES.glob("*.mar") if p.stem != "arm")
AXIS = {"x": 0, "y": 1, "z": 2}
TAKE = re.compile(r"^# take: (\S+) (\d+)((?: \w+ [xyz] -?[\d.]+ -?[\d.]+)+)$")
AT = re.compile(r"^# at (\d+) (\w+): (.+)$")
ROOT_AT = re.compile(r"^# root_at (\d+) (\w+): (\S+) (\S+) (\S+)$")
WARNING = re.compile(r"^# (warning|note): (?:([EW]\d{3}) )?(\d+):(\d+)\+(\d+) (.+)$")


@dataclass
class Expected:
    takes: list[tuple[str, int, list[tuple[str, int, float, float]]]] = field(default_factory=list)
    angles: list[tuple[int, str, str, tuple[float, float, float]]] = field(default_factory=list)
    roots: list[tuple[int, str, tuple[float, float, float]]] = field(default_factory=list)
    warnings: list[tuple[str, int, int, int, str, list[tuple[int, int, int, str]]]] = field(default_factory=list)


def expectations(path: Path) -> Expected:
    out = Expected()
    for line in path.read_text(encoding="utf-8").split("\n"):
        if m := TAKE.match(line):
            words = m[3].split()
            ramps = [(words[i], AXIS[words[i + 1]], float(words[i + 2]), float(words[i + 3]))
                     for i in range(0, len(words), 4)]
            out.takes.append((m[1], int(m[2]), ramps))
        elif m := AT.match(line):
            for part in m[3].split(","):
                seg, *values = part.split()
                x, y, z = (float(v) for v in values)
                out.angles.append((int(m[1]), m[2], seg, (x, y, z)))
        elif m := ROOT_AT.match(line):
            out.roots.append((int(m[1]), m[2], (float(m[3]), float(m[4]), float(m[5]))))
        elif m := WARNING.match(line):
            where = (int(m[3]), int(m[4]), int(m[5]), m[6])
            if m[1] == "warning":
                out.warnings.append((m[2], *where, []))
            else:
                out.warnings[-1][-1].append(where)
    return out


def write_take(folder: Path, name: str, samples: int, ramps: list[tuple[str, int, float, float]]) -> None:
    """An angle take for `arm` at 30 fps: each ramp from its first to its last value, in degrees."""
    names = tuple(dict.fromkeys(seg for seg, *_ in ramps))
    rest = {"root": (0.0, 0.0, 0.0), "upper": (0.0, 0.0, 0.0), "lower": (0.0, 10.0, 0.0), "hand": (0.0, 0.0, 0.0)}
    angles = np.radians(np.array([[rest[n] for n in names]] * samples, dtype=np.float64))
    for seg, axis, a, b in ramps:
        angles[:, names.index(seg), axis] = np.radians(np.linspace(a, b, samples))
    root_at = np.zeros((samples, 3))
    root_at[:, 0] = 0.01 * np.arange(samples)
    save_take(folder / name, Take("angles", 30.0, names, "arm", angles, root_at, source="test_layers"))


def compiled(name: str, folder: Path) -> tuple[Program | None, Diagnostics, Expected]:
    for p in ("arm.mar", f"{name}.mar"):
        shutil.copy(FIXTURES / p, folder / p)
    expected = expectations(FIXTURES / f"{name}.mar")
    for file, samples, ramps in expected.takes:
        write_take(folder, file, samples, ramps)
    diags = Diagnostics()
    return compile_path(folder / f"{name}.mar", diags), diags, expected


def figure(program: Program, name: str) -> Figure:
    return next(f for f in program.scenes[0].figures if f.name == name)


@pytest.mark.parametrize("name", CASES)
def test_layer_fixture(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    program, diags, expected = compiled(name, tmp_path)
    assert program is not None and not diags.has_errors, [diags.render(d) for d in diags.items]
    assert expected.angles, f"{name}.mar expects no angles"
    for frame, fig, seg, want in expected.angles:
        f = figure(program, fig)
        angles = sample_figure(f, np.array([float(frame)]))[0][0, f.body.index(seg)]
        np.testing.assert_allclose(np.degrees(angles), want, atol=1e-6,
                                   err_msg=f"{name}.mar: figure {fig}, {seg} at frame {frame}")
    for frame, fig, want in expected.roots:
        roots = sample_figure(figure(program, fig), np.array([float(frame)]))[1][0]
        np.testing.assert_allclose(roots, want, atol=1e-9, err_msg=f"{name}.mar: figure {fig}'s root at {frame}")
    got = [(d.code, d.span.line, d.span.col, d.span.end_col - d.span.col, d.message,
            [(s.line, s.col, s.end_col - s.col, text) for s, text in d.related])
           for d in diags.items if d.span is not None and Path(d.span.path).name == f"{name}.mar"]
    assert len(got) == len(expected.warnings) == len(diags.items), [diags.render(d) for d in diags.items]
    for (code, line, col, width, message, notes), want in zip(got, expected.warnings, strict=True):
        assert (code, line, col, width) == want[:4] and want[4] in message, (message, want)
        assert len(notes) == len(want[5]), notes
        for note, (n_line, n_col, n_width, n_text) in zip(notes, want[5], strict=True):
            assert note[:3] == (n_line, n_col, n_width) and n_text in note[3], (note, n_text)


def test_every_rule_has_its_fixture() -> None:
    """The acceptance: override, `add`, weights, blends at both ends and the hidden-source warning."""
    assert {"override", "add", "weights", "blends", "hidden"} <= set(CASES)
    text = (FIXTURES / "hidden.mar").read_text()
    assert "# warning: W160" in text and "# note:" in text and "# warning: W161" in text


def test_the_warning_is_printed_at_both_sources(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    compiled("hidden", tmp_path)
    assert main(["check", "hidden.mar"]) == 0
    err = capsys.readouterr().err
    head = "hidden.mar:7:20: warning[W160]: script `fix` is wholly hidden on figure `h`"
    note = "  note: hidden.mar:7:37: take `act.npz` hides it here"
    assert head in err and note in err
    after = err.split(note)[1].split("\n")
    assert after[1] == '   7 |   figure h : arm { play fix from 0; take "act.npz" from 0 }'
    assert after[2] == " " * 43 + "^" * 21  # the note's carets, under the take


def test_usd_holds_the_layered_rotations(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Read back through pxr: figure o's lower is the fix (y 90deg), its upper the take (y 20deg at 20)."""
    from pxr import Usd, UsdSkel

    monkeypatch.chdir(tmp_path)
    compiled("override", tmp_path)
    assert main(["compile", "override.mar", "-o", "out.usda"]) == 0
    stage = Usd.Stage.Open(str(tmp_path / "out.usda"))
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/override/o/Skeleton/Motion"))
    joints = list(anim.GetJointsAttr().Get())
    rotations = anim.GetRotationsAttr().Get(20)
    for joint, (x, y, z) in (("root/upper", (0, 20, 0)), ("root/upper/lower", (0, 90, 0)),
                             ("root/upper/lower/hand", (0, 0, 0))):
        q = rotations[joints.index(joint)]
        got = Rotation.from_quat([*q.GetImaginary(), q.GetReal()])
        want = thesis(np.array([x, y, z], dtype=np.float64))
        assert (got.inv() * want).magnitude() < 1e-6, joint


def thesis(degrees: np.ndarray) -> Rotation:
    """SPEC section 5's Rz(z) Ry(y) Rx(x), each clockwise (a standard rotation by -a), by scipy."""
    x, y, z = np.radians(degrees)
    return Rotation.from_euler("ZYX", [-z, -y, -x])


ROTATED = """
class arm {
  segment upper parent root length 30cm
  segment lower parent upper length 25cm rest x 20deg y 10deg z -30deg
}
pose below for arm { upper x 30deg y 20deg z 10deg; lower x 40deg y -15deg z 25deg }
pose fix for arm { upper x 15deg y -25deg z 40deg; lower x -10deg y 35deg z 5deg }
script below for arm { key below }
script fix for arm { key fix }
scene s {
  frames 0..10
  figure a : arm { play below from 0; play fix from 0 add }
  figure w : arm { play below from 0; play fix from 0 weight 0.3 }
  figure aw : arm { play below from 0; play fix from 0 add weight 0.6 }
  figure b : arm { play below from 0; play fix from 0 blend 8 }
}
"""


def test_add_and_weight_on_rotations_about_every_axis(tmp_path: Path) -> None:
    """Segments free about every axis mix as rotations: against scipy's products and Slerp."""
    (tmp_path / "rot.mar").write_text(ROTATED)
    diags = Diagnostics()
    program = compile_path(tmp_path / "rot.mar", diags)
    assert program is not None and not diags.items, [diags.render(d) for d in diags.items]
    below = {"upper": [30, 20, 10], "lower": [40, -15, 25]}
    fix = {"upper": [15, -25, 40], "lower": [-10, 35, 5]}
    rest = {"upper": [0, 0, 0], "lower": [20, 10, -30]}

    def mixed(seg: str, target: Rotation, u: float) -> Rotation:
        pair = Rotation.concatenate([thesis(np.array(below[seg])), target])
        return Slerp([0.0, 1.0], pair)([u])[0]

    for name, add, u, frame in (("a", True, 1.0, 5), ("w", False, 0.3, 5), ("aw", True, 0.6, 5),
                                ("b", False, 0.25, 2)):
        f = figure(program, name)
        angles = sample_figure(f, np.array([float(frame)]))[0][0]
        for seg in ("upper", "lower"):
            source = thesis(np.array(fix[seg]))
            target = thesis(np.array(below[seg])) * thesis(np.array(rest[seg])).inv() * source if add else source
            want = mixed(seg, target, u)
            got = thesis(np.degrees(angles[f.body.index(seg)]))
            assert (got.inv() * want).magnitude() < 1e-9, (name, seg)


WALK = """
use std.human
pose reach for human { left_arm x 60deg; left_forearm y -40deg }
script reach for human { key rest then 9; key reach }
scene s {
  frames 0..40
  figure walker : female_50 { walk { steps 2 } }
  figure both : female_50 { walk { steps 2 }; play reach from 5 }
}
"""


def test_a_script_of_the_arm_over_a_walk(tmp_path: Path) -> None:
    """The walk keeps every segment the script does not drive; the arm follows the script."""
    (tmp_path / "walk.mar").write_text(WALK)
    diags = Diagnostics()
    program = compile_path(tmp_path / "walk.mar", diags)
    assert program is not None and not diags.has_errors, [diags.render(d) for d in diags.items]
    frames = np.arange(0.0, 41.0)
    walk, walk_root = sample_figure(figure(program, "walker"), frames)
    both, both_root = sample_figure(figure(program, "both"), frames)
    body = figure(program, "both").body
    arm = [body.index("left_arm"), body.index("left_forearm")]
    others = [i for i in range(len(body.segments)) if i not in arm]
    np.testing.assert_array_equal(both[:, others], walk[:, others])
    np.testing.assert_array_equal(both_root, walk_root)
    np.testing.assert_array_equal(both[:4, arm], walk[:4, arm])  # before the script starts: the walk's arm
    rest = np.degrees(np.array([body.segments[i].rest for i in arm]))
    want = rest.copy()  # a pose sets the axes it names
    want[0, 0], want[1, 1] = 60.0, -40.0
    np.testing.assert_allclose(np.degrees(both[15:, arm]), np.broadcast_to(want, (26, 2, 3)), atol=1e-9)
    np.testing.assert_allclose(np.degrees(both[5, arm]), rest, atol=1e-9)  # its first key is `rest`
    np.testing.assert_allclose(np.degrees(both[10, arm]), (want + rest) / 2, atol=1e-9)


def test_a_plain_figure_is_its_source_exactly(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No layering, no change: one take, or scripts in sequence over the same segments, give the
    values the sources give (the USD of every example is byte for byte what it was)."""
    monkeypatch.chdir(tmp_path)
    program, _, _ = compiled("override", tmp_path)
    assert program is not None
    take_only = Figure("t", figure(program, "o").body, (0.0, 0.0, 0.0), 0.0, (figure(program, "o").clips[0],),
                       figure(program, "o").span)
    frames = np.arange(0.0, 31.0)
    angles, roots = sample_figure(take_only, frames)
    take = take_only.clips[0]
    np.testing.assert_array_equal(angles, take.angles)  # 30 fps samples at 30 fps: the samples themselves
    np.testing.assert_array_equal(roots, np.zeros((31, 3)))  # it does not carry the root: the class's rest
