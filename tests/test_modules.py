"""Modules (issue 6): qualified `use`, the project root, the module errors, and std.spider.

Each project lives under tests/fixtures/modules/ (docs/modules.md, docs/std-spider.md). The
commands run in the fixture's folder, so paths in messages read as a user would see them.
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body
from marionette_lang.runtime import fk
from marionette_lang.runtime.skeleton import skeleton

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "modules"
ROOT = Path(__file__).resolve().parents[1]


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    status = main(args)
    return status, capsys.readouterr().err


def errors(err: str, code: str) -> list[str]:
    """The header lines of `code` diagnostics in `err`."""
    return [line for line in err.splitlines() if f"[{code}]:" in line]


def codes(err: str) -> list[str]:
    return [line.split("[", 1)[1].split("]", 1)[0] for line in err.splitlines()
            if "error[" in line or "warning[" in line]


@pytest.fixture
def at(monkeypatch: pytest.MonkeyPatch):
    """Run in a fixture folder: `at("qualified")`."""
    def go(folder: str | Path) -> Path:
        path = folder if isinstance(folder, Path) else FIXTURES / folder
        monkeypatch.chdir(path)
        return path
    return go


def stage_of(path: Path):
    from pxr import Usd

    stage = Usd.Stage.Open(str(path))
    assert stage is not None
    return stage


def joints(stage, prim: str) -> list[str]:
    from pxr import UsdSkel

    return [str(j) for j in UsdSkel.Skeleton(stage.GetPrimAtPath(f"{prim}/Skeleton")).GetJointsAttr().Get()]


def typed(stage, prim: str) -> tuple[str, str]:
    """A figure's `marionette:class` and `marionette:species` customData."""
    p = stage.GetPrimAtPath(prim)
    return p.GetCustomDataByKey("marionette:class"), p.GetCustomDataByKey("marionette:species")


# --- qualified use, end to end -------------------------------------------------------------------

def test_qualified_use_compiles_to_usd(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Classes, species, poses and scripts of two modules, named through their aliases, in USD."""
    at("qualified")
    status, err = run(["compile", "main.mar", "-o", str(tmp_path / "main.usda")], capsys)
    assert status == 0, err
    stage = stage_of(tmp_path / "main.usda")
    assert typed(stage, "/hello/bob") == ("humans.human", "humans.female_50")
    assert typed(stage, "/hello/ann") == ("humans.human", "humans.tall")
    # robots.mar has its own `human` and `female_50`: qualified, they do not clash with std.human's.
    assert typed(stage, "/hello/robo") == ("robots.human", "robots.female_50")
    assert joints(stage, "/hello/robo") == ["root", "root/arm", "root/arm/arm_end"]
    assert len(joints(stage, "/hello/bob")) == 22 + 5  # std.human's segments and its five leaves' end joints


def test_qualified_motion_is_the_plain_motion(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`humans.female_50` playing `humans.wave` is exactly `female_50` playing `wave` brought in plainly."""
    from pxr import UsdSkel

    at("qualified")
    for name in ("main", "plain"):
        status, err = run(["compile", f"{name}.mar", "-o", str(tmp_path / f"{name}.usda")], capsys)
        assert status == 0, err
    motions = []
    for name in ("main", "plain"):
        stage = stage_of(tmp_path / f"{name}.usda")
        anim = UsdSkel.Animation(stage.GetPrimAtPath("/hello/bob/Skeleton/Motion"))
        motions.append([np.array(anim.GetRotationsAttr().Get(f)) for f in range(30)])
    assert all(np.array_equal(a, b) for a, b in zip(*motions, strict=True))
    assert not np.array_equal(motions[0][0], motions[0][12])  # it does move


def test_via_a_qualified_tracker(at, capsys: pytest.CaptureFixture[str]) -> None:
    """`via humans.suit` finds the module's tracker: the take gets as far as its missing calibration."""
    at("qualified")
    status, err = run(["check", "via.mar"], capsys)
    assert status == 1
    assert codes(err) == ["E125"], err
    assert "tracker `humans.suit` has no `calibration`" in err


def test_two_modules_with_one_name_qualified(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("clash")
    assert run(["check", "qualified_ok.mar"], capsys) == (0, "")


def test_a_qualified_library_module(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "s.mar").write_text("use std.human as h\nscene s {\n  figure a : h.male_50 { }\n}\n")
    diags = Diagnostics()
    program = compile_path(tmp_path / "s.mar", diags)
    assert program is not None, diags.items
    assert program.scene("s").figures[0].body.name == "h.male_50"


def test_as_stays_a_name_elsewhere() -> None:
    """`as` is a keyword only after a `use` path: a segment may still be called `as`."""
    source = "class c {\n  segment as parent root length 1cm\n}\npose p for c { as x 1deg }\n"
    from marionette_lang.grammar import parse

    assert parse(source, "c.mar", Diagnostics()) is not None


# --- the include chain and the module errors ------------------------------------------------------

def test_include_cycle_names_the_chain(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("cycle")
    status, err = run(["check", "a.mar"], capsys)
    assert status == 1
    cycle = "c.mar:1:1: error[E011]: include cycle: b.mar -> c.mar -> b.mar (entered from a.mar)"
    assert errors(err, "E011") == [cycle]
    status, err = run(["check", "q1.mar"], capsys)  # a qualified `use` closes a cycle too
    assert status == 1 and "include cycle: q1.mar -> q2.mar -> q1.mar" in err, err


def test_same_name_in_two_modules(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("clash")
    status, err = run(["check", "main.mar"], capsys)
    assert status == 1
    # One short header; each definition with its include chain on a line of its own, under the source.
    assert err.splitlines() == [
        "lib/b.mar:4:1: error[E133]: pose `wave_arm` is defined in two modules brought in unqualified",
        "   4 | pose wave_arm for human {",
        "       ^^^^^^^^^^^^^",
        "  defined at lib/a.mar:3 (include chain: main.mar -> lib/a.mar)",
        "  and at lib/b.mar:4 (include chain: main.mar -> lib/mid.mar -> lib/b.mar)",
        "  hint: bring one of them in qualified, `use \"FILE.mar\" as NAME`, and write `NAME.wave_arm` for its pose"]
    status, err = run(["check", "redefine.mar"], capsys)  # redefining what a file brings in stays E031
    assert status == 1 and codes(err) == ["E031"], err
    assert ("pose `wave_arm` is already defined as a pose at lib/a.mar:3 (include chain: redefine.mar -> lib/a.mar)"
            in err)


def test_a_redefinition_names_the_include_chain(at, capsys: pytest.CaptureFixture[str]) -> None:
    """E031 across files (own2.mar -> mid.mar -> lib.mar): the chain, and a hint that keeps both."""
    at("redefine")
    status, err = run(["check", "own2.mar"], capsys)
    assert status == 1 and codes(err) == ["E031"], err
    [line] = errors(err, "E031")
    assert line == ("own2.mar:4:1: error[E031]: class `human` is already defined as a class at lib.mar:1 "
                    "(include chain: own2.mar -> mid.mar -> lib.mar)"), line
    assert ("hint: rename this class, or keep both: write `use \"mid.mar\" as NAME` and `NAME.human` for the class "
            "of lib.mar") in err, err


def test_the_std_library_is_named_std_in_messages(at, capsys: pytest.CaptureFixture[str]) -> None:
    """Messages and include chains name the library `std.human`, never its install path."""
    from marionette_lang.compiler.source import STD_DIR

    at("redefine")  # the library is outside this folder, so a path to it would be absolute
    human = (STD_DIR / "human.mar").read_text(encoding="utf-8").split("\n")
    line = next(i for i, text in enumerate(human, 1) if text.startswith("class human"))
    status, err = run(["check", "std_own.mar"], capsys)
    assert status == 1 and codes(err) == ["E031"], err
    assert (f"std_own.mar:4:1: error[E031]: class `human` is already defined as a class at std.human:{line} "
            "(include chain: std_own.mar -> std.human)") in err
    assert "hint: rename this class, or keep both: write `use std.human as NAME` and `NAME.human`" in err
    status, err = run(["check", "std_clash.mar"], capsys)
    assert status == 1 and codes(err) == ["E133"], err
    assert f"  defined at std.human:{line} (include chain: std_clash.mar -> std.human)\n" in err
    status, err = run(["check", "std_alias.mar"], capsys)
    assert status == 1 and codes(err) == ["E136"], err
    assert ("module `h` (std.human) has no class or species `femal_50` (include chain: std_alias.mar -> std.human)"
            in err)
    for name in ("std_own.mar", "std_clash.mar", "std_alias.mar"):
        err = run(["check", name], capsys)[1]
        assert err and str(STD_DIR) not in err and "std/human.mar" not in err, err


def test_alias_clashes(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("aliases")
    status, err = run(["check", "two.mar"], capsys)
    assert status == 1 and codes(err) == ["E134"], err
    assert ("two.mar:2:1: error[E134]: module alias `lib` names two modules: lib/one.mar at two.mar:1, and "
            "lib/two.mar here (include chain: two.mar)") in err
    status, err = run(["check", "name.mar"], capsys)
    assert status == 1 and codes(err) == ["E134"], err
    assert "module alias `wave` clashes with script `wave` at name.mar:4 (include chain: name.mar)" in err


def test_unknown_alias(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("aliases")
    status, err = run(["check", "unknown.mar"], capsys)
    assert status == 1 and codes(err) == ["E135"], err  # and no follow-on "unknown class" from later stages
    assert ("unknown.mar:4:14: error[E135]: unknown module alias `peple` in `peple.female_50` "
            "(include chain: unknown.mar)") in err
    assert "hint: did you mean `people.female_50`?" in err


def test_unknown_name_in_a_module(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("aliases")
    status, err = run(["check", "missing_name.mar"], capsys)
    assert status == 1 and codes(err) == ["E136"], err
    assert ("missing_name.mar:4:14: error[E136]: module `people` (lib/one.mar) has no class or species `femal_50` "
            "(include chain: missing_name.mar -> lib/one.mar)") in err
    assert "did you mean `people.female_50`" in err
    status, err = run(["check", "nested.mar"], capsys)  # in a file two `use`s down
    assert status == 1 and codes(err) == ["E136"], err
    assert ("lib/parts.mar:3:15: error[E136]: module `people` (lib/one.mar) has no pose `arm_upp` "
            "(include chain: nested.mar -> lib/parts.mar -> lib/one.mar)") in err
    assert "did you mean `people.arm_up`?" in err


def test_a_module_sees_only_what_it_brings_in(at, capsys: pytest.CaptureFixture[str]) -> None:
    """lib/leaky.mar names `human` without `use std.human`; its includer's `human` does not leak in."""
    at("aliases")
    status, err = run(["check", "leaky.mar"], capsys)
    assert status == 1 and codes(err) == ["E030"], err
    assert ("lib/leaky.mar:2:16: error[E030]: unknown class `human` in module lib/leaky.mar "
            "(include chain: leaky.mar -> lib/leaky.mar)") in err
    assert "add `use std.human`" in err


# --- the project root ------------------------------------------------------------------------------

def test_dotdot_out_of_the_root(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    at("escape/project")
    status, err = run(["check", "dotdot.mar"], capsys)
    assert status == 1 and codes(err) == ["E130"], err  # and no "unknown class `pod`" after it
    [line] = errors(err, "E130")
    assert line.startswith("lib/inner.mar:2:1: error[E130]: `use \"../../outside.mar\"` climbs out of the project "
                           f"root `{FIXTURES / 'escape' / 'project'}` with `..` (include chain: dotdot.mar -> "
                           "lib/inner.mar -> "), line
    assert "--allow-outside-root" in err
    assert run(["check", "--allow-outside-root", "dotdot.mar"], capsys) == (0, "")
    status, err = run(["compile", "--allow-outside-root", "dotdot.mar", "-o", str(tmp_path / "o.usda")], capsys)
    assert status == 0 and (tmp_path / "o.usda").is_file(), err


def test_absolute_path(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    at(tmp_path)
    outside = FIXTURES / "escape" / "outside.mar"
    (tmp_path / "inside.mar").write_text("class pod {\n  segment arm parent root length 1cm\n}\n")
    for target in (outside, tmp_path / "inside.mar"):  # even a path inside the root is refused
        (tmp_path / "abs.mar").write_text(f'use "{target}"\nscene s {{\n  frames 0..1\n  figure p : pod {{ }}\n}}\n')
        status, err = run(["check", "abs.mar"], capsys)
        assert status == 1 and codes(err) == ["E131"], err
        assert (f'abs.mar:1:1: error[E131]: `use "{target}"` is an absolute path (the project root is '
                f"`{tmp_path.resolve()}`) (include chain: abs.mar -> ") in err
        assert run(["check", "--allow-outside-root", "abs.mar"], capsys) == (0, "")


def _link(link: Path, target: Path) -> None:
    try:
        os.symlink(target, link)
    except (OSError, NotImplementedError) as exc:  # Windows without the privilege
        pytest.skip(f"cannot create a symbolic link: {exc}")


def test_symbolic_link_out_of_the_root(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    project = tmp_path / "project"
    shutil.copytree(FIXTURES / "escape" / "project", project)
    _link(project / "lib" / "linked.mar", FIXTURES / "escape" / "outside.mar")
    at(project)
    status, err = run(["check", "via_link.mar"], capsys)
    assert status == 1 and codes(err) == ["E132"], err
    assert ('via_link.mar:2:1: error[E132]: `use "lib/linked.mar"` goes through the symbolic link `lib/linked.mar` '
            f"to `{FIXTURES / 'escape' / 'outside.mar'}`, outside the project root `{project.resolve()}` "
            "(include chain: via_link.mar -> ") in err
    assert run(["check", "--allow-outside-root", "via_link.mar"], capsys) == (0, "")
    # A link that stays inside the root is fine.
    (project / "lib" / "linked.mar").unlink()
    (project / "pod.mar").write_text("class pod {\n  segment arm parent root length 1cm\n}\n")
    _link(project / "lib" / "linked.mar", project / "pod.mar")
    assert run(["check", "via_link.mar"], capsys) == (0, "")


def test_root_from_a_parent_marionette_toml(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    at("rootfind")
    assert run(["check", "scenes/deep/main.mar"], capsys) == (0, "")
    # Without the marionette.toml the root is the compiled file's folder, and `../../lib` leaves it.
    shutil.copytree(FIXTURES / "rootfind", tmp_path / "rootfind", ignore=shutil.ignore_patterns("marionette.toml"))
    at(tmp_path / "rootfind")
    status, err = run(["check", "scenes/deep/main.mar"], capsys)
    assert status == 1 and codes(err) == ["E130"], err


def test_marionette_toml_errors(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("badtoml")
    status, err = run(["check", "invalid/main.mar"], capsys)
    assert status == 1 and codes(err) == ["E137"], err
    assert ("invalid/marionette.toml:1:9: error[E137]: `invalid/marionette.toml` is not valid TOML: Expected ']' "
            "at the end of a table declaration") in err
    status, err = run(["check", "unknown_key/main.mar"], capsys)  # unknown keys only warn
    assert status == 0 and codes(err) == ["W137", "W137"], err
    assert "unknown key `project.version` (ignored)" in err and "unknown entry `build` (ignored)" in err


# --- std.spider ------------------------------------------------------------------------------------

SPIDER_SEGMENTS = 1 + 2 + 8 * 3
SPIDER_LEAVES = 2 + 8


def test_spider_scene_compiles_to_usd(at, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Both species, one through `use std.spider as sp`, written and read back (the writer self-checks)."""
    at("spider")
    for out in ("spiders.usda", "spiders.usdc"):
        status, err = run(["compile", "scene.mar", "-o", str(tmp_path / out)], capsys)
        assert status == 0, err
    stage = stage_of(tmp_path / "spiders.usda")
    for figure, species in (("big", "tarantula"), ("small", "house_spider")):
        names = joints(stage, f"/spiders/{figure}")
        assert len(names) == SPIDER_SEGMENTS + SPIDER_LEAVES
        assert "root/leg_r4_coxa/leg_r4_femur/leg_r4_tibia/leg_r4_tibia_end" in names
        assert typed(stage, f"/spiders/{figure}") == ("spider", species)


def test_spider_limits_are_enforced(at, capsys: pytest.CaptureFixture[str]) -> None:
    at("spider")
    status, err = run(["check", "over_limit.mar"], capsys)
    assert status == 1 and codes(err) == ["E040"], err
    assert "over_limit.mar:4:16: error[E040]: `leg_l2_femur` y 95deg is outside its limit -20deg..80deg" in err
    status, err = run(["check", "--clamp", "over_limit.mar"], capsys)
    assert status == 0 and codes(err) == ["W040"], err


def test_the_spider_example_compiles(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, err = run(["compile", str(ROOT / "examples" / "spider.mar"), "-o", str(tmp_path / "s.usda")], capsys)
    assert status == 0, err


@pytest.fixture(scope="module")
def spiders(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Body]:
    path = tmp_path_factory.mktemp("spider") / "s.mar"
    path.write_text("use std.spider\nscene s {\n  figure a : tarantula { }\n  figure b : house_spider { }\n}\n")
    diags = Diagnostics()
    program = compile_path(path, diags)
    assert program is not None and not diags.items, diags.items
    return {b.name: b for b in program.bodies}


def world(body: Body, changes: dict[tuple[str, int], float] | None = None) -> dict[str, np.ndarray]:
    """Joint name -> world position (m) with the rest angles, some of them replaced (degrees)."""
    angles = np.array([s.rest for s in body.segments], dtype=float)
    for (segment, axis), value in (changes or {}).items():
        angles[body.index(segment), axis] = math.radians(value)
    skel = skeleton(body)
    local = fk.local_transforms(skel, fk.joint_angles(skel, angles[None]), np.array([body.root_at]))
    frames = fk.world_transforms(skel, local)[0]
    return {p.rsplit("/", 1)[-1]: m[:3, 3] for p, m in zip(skel.paths, frames, strict=True)}


def doc_segments() -> list[list[str]]:
    text = (ROOT / "docs" / "std-spider.md").read_text(encoding="utf-8")
    rows = []
    for line in text[text.index("## Segments"):].splitlines()[1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            break
    return rows[2:]


def test_spider_doc_table_matches_the_class(spiders: dict[str, Body]) -> None:
    body = spiders["spider"]
    rows = doc_segments()
    assert [r[0].strip("`") for r in rows] == [s.name for s in body.segments]
    for name, parent, length, radius, rest, *limits in rows:
        seg = body.segments[body.index(name.strip("`"))]
        assert (None if parent == "-" else parent.strip("`")) == (
            None if seg.parent < 0 else body.segments[seg.parent].name), name
        assert (seg.length, seg.radius) == pytest.approx((float(length) / 100, float(radius) / 100), abs=1e-12)
        assert np.degrees(seg.rest) == pytest.approx([float(v) for v in rest.split(",")], abs=1e-9), name
        for cell, limit in zip(limits, seg.limits, strict=True):
            assert (cell == "free") == (limit is None), name
            if limit is not None:
                assert np.degrees(limit) == pytest.approx([float(v) for v in cell.split("..")], abs=1e-9), name


def test_spider_stands_on_the_ground(spiders: dict[str, Body]) -> None:
    """Every tip on z = 0 in the rest pose, for both species; left legs on +Y, mirrored on the right."""
    for name, span in (("tarantula", 0.11), ("house_spider", 0.044)):
        pos = world(spiders[name])
        for side in "lr":
            for n in range(1, 5):
                tip = pos[f"leg_{side}{n}_tibia_end"]
                assert tip[2] == pytest.approx(0.0, abs=1e-7), (name, side, n)
                assert (tip[1] > 0) == (side == "l")
                mirror = pos[f"leg_{'r' if side == 'l' else 'l'}{n}_tibia_end"]
                assert tip == pytest.approx(mirror * [1, -1, 1], abs=1e-12)
        across = max(p[1] for p in pos.values()) - min(p[1] for p in pos.values())
        assert across == pytest.approx(span, rel=0.03), name
        assert pos["abdomen"][2] - spiders[name].segments[spiders[name].index("abdomen")].radius > 0


def test_spider_motion_directions(spiders: dict[str, Body]) -> None:
    """The table "Direction of each joint's motion" in docs/std-spider.md."""
    body = spiders["spider"]
    rest = world(body)

    def moved(segment: str, axis: int, value: float, joint: str) -> np.ndarray:
        return world(body, {(segment, axis): value})[joint] - rest[joint]

    assert moved("leg_l1_coxa", 2, -25, "leg_l1_tibia_end")[0] > 0  # left coxa z toward 0: forward
    assert moved("leg_l1_coxa", 2, -55, "leg_l1_tibia_end")[0] < 0  # away from 0: back
    assert moved("leg_r1_coxa", 2, 25, "leg_r1_tibia_end")[0] > 0  # the mirror
    assert moved("leg_l1_femur", 1, 70, "leg_l1_tibia")[2] > 0  # femur y up: the knee rises
    assert moved("leg_l1_femur", 1, -20, "leg_l1_tibia")[2] < 0
    radial = np.array([math.cos(math.radians(40)), math.sin(math.radians(40)), 0.0])
    assert moved("leg_l1_tibia", 1, -140, "leg_l1_tibia_end") @ radial < 0  # folds in under the knee
    assert moved("leg_l1_tibia", 1, -40, "leg_l1_tibia_end") @ radial > 0  # straightens out
    assert moved("abdomen", 1, 105, "abdomen_end")[2] < 0  # dips
    assert moved("abdomen", 1, 75, "abdomen_end")[2] > 0  # lifts
    assert moved("abdomen", 2, 15, "abdomen_end")[1] > 0  # swings left
