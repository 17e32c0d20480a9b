"""`marionette diff`: fixture pairs compared exactly, `--motion` against an independent FK, and git
(the external-diff driver and `REV:path`) in real temporary repositories."""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main

ROOT = Path(__file__).absolute().parent.parent
FIXTURES = ROOT / "tests" / "fixtures" / "diff"
PAIRS = sorted(p.name for p in FIXTURES.iterdir() if (p / "expected.txt").is_file())
DRIVER = f"{sys.executable} -m marionette_lang diff --git"


def diff(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    status = main(["diff", *map(str, args)])
    out = capsys.readouterr()
    return status, out.out, out.err


@pytest.mark.parametrize("name", PAIRS)
def test_fixture_pairs(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    expected = (FIXTURES / name / "expected.txt").read_text()
    status, out, err = diff(capsys, FIXTURES / name / "old.mar", FIXTURES / name / "new.mar")
    assert out == expected, err
    assert status == (1 if expected else 0)


def test_the_pairs_cover_the_brief() -> None:
    assert {"segment_change", "pose_change", "keys", "scene_change", "no_change", "species_change"} <= set(PAIRS)
    layers = (FIXTURES / "layers" / "expected.txt").read_text()  # issue 16: a changed add, weight, blend
    assert all(word in layers for word in (": layer replace -> add", ": weight ", ": blend "))
    keys = (FIXTURES / "keys" / "expected.txt").read_text()
    assert all(word in keys for word in (" inserted: ", " removed: ", " retimed: frame ", " ease ", "interpolate "))


def test_a_version_equals_itself(capsys: pytest.CaptureFixture[str]) -> None:
    for example in ("wave", "duet", "walk"):
        assert diff(capsys, ROOT / "examples" / f"{example}.mar", ROOT / "examples" / f"{example}.mar") == (0, "", "")


def test_trouble_is_status_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = FIXTURES / "no_change" / "old.mar"
    status, out, err = diff(capsys, good, tmp_path / "missing.mar")
    assert (status, out) == (2, "") and "cannot read" in err
    bad = tmp_path / "bad.mar"
    bad.write_text("marionette 1\npose p for nobody { }\n")
    status, out, err = diff(capsys, bad, good)
    assert (status, out) == (2, "") and "error[E030]" in err
    assert diff(capsys, good)[0] == 2
    assert diff(capsys, good, good, good)[0] == 2


# -- --motion ---------------------------------------------------------------------------------------
MOTION = re.compile(r"scene (\w+): figure (\w+): joint (\w+) moved ([0-9.e-]+)m at frame (\d+)")


def chain_positions(upper_y: float, at: np.ndarray, facing: float) -> dict[str, np.ndarray]:
    """The motion pair's arm by hand: upper turns about y at the root (1m up); lower sits 50cm along
    it, lower's end 90cm along it (lower keeps its rest); the figure is placed by Rz(facing), then at."""
    c, s = math.cos(upper_y), math.sin(upper_y)
    along = np.array([s, 0.0, c])  # Ry(upper_y) applied to +z
    cf, sf = math.cos(facing), math.sin(facing)
    place = np.array([[cf, -sf, 0.0], [sf, cf, 0.0], [0.0, 0.0, 1.0]])
    root = np.array([0.0, 0.0, 1.0])
    return {"lower": at + place @ (root + 0.5 * along), "lower_end": at + place @ (root + 0.9 * along)}


def test_motion_reports_exactly_the_joints_a_pose_moves(capsys: pytest.CaptureFixture[str]) -> None:
    pair = FIXTURES / "motion_pose"
    status, out, _ = diff(capsys, "--motion", pair / "old.mar", pair / "new.mar")
    assert status == 1
    assert out.startswith((pair / "expected.txt").read_text())  # the semantic lines, then the motion
    found = [MOTION.fullmatch(line) for line in out.splitlines() if " moved " in line]
    assert all(found)
    rows = [(m[3], float(m[4]), int(m[5])) for m in found if m is not None]
    assert [r[0] for r in rows] == ["lower_end", "lower"]  # the largest first; root, upper and other not at all
    # Independently: the key `reach` is at frame 10, linear from rest (0) before and back to it after.
    frames = np.arange(0, 21)
    weight = np.clip(np.minimum(frames, 20 - frames) / 10, 0, 1)
    at, facing = np.array([1.0, 2.0, 0.0]), math.radians(30)
    for joint, value, frame in rows:
        dev = [np.linalg.norm(chain_positions(w * math.radians(40), at, facing)[joint]
                              - chain_positions(w * math.radians(30), at, facing)[joint]) for w in weight]
        assert frame == int(np.argmax(dev)) == 10
        assert value == pytest.approx(max(dev), rel=1e-5)
        length = 0.5 if joint == "lower" else 0.9
        assert value == pytest.approx(2 * length * math.sin(math.radians(5)), rel=1e-5)  # the chord of 10deg


def test_motion_is_silent_when_nothing_moves(capsys: pytest.CaptureFixture[str]) -> None:
    pair = FIXTURES / "no_change"
    assert diff(capsys, "--motion", pair / "old.mar", pair / "new.mar") == (0, "", "")


# -- git ------------------------------------------------------------------------------------------
LIB = """marionette 1
use std.human
pose arm_up for human { left_arm x 10deg y -20deg }
"""
SCENE = """marionette 1
use "../lib/poses.mar"
script wave for human {
  key rest   then 12
  key arm_up then 8
  key rest
}
scene wave { frames 0..40; figure alice : female_50 { play wave from 0 } }
"""


def git(repo: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "GIT_CONFIG_NOSYSTEM": "1", "HOME": str(repo.parent), "PYTHONPATH": str(ROOT)}
    return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, check=False, env=env)


@pytest.fixture
def repo(tmp_path: Path) -> Path:
    """Two commits: the second moves the pose (in a used file) and retimes a key."""
    root = tmp_path / "repo"
    (root / "lib").mkdir(parents=True)
    (root / "scenes").mkdir()
    for args in (("init", "-q"), ("config", "user.name", "Test"), ("config", "user.email", "test@example.com")):
        assert git(root, *args).returncode == 0
    (root / ".gitattributes").write_text("*.mar diff=marionette\n")
    (root / "marionette.toml").write_text('[project]\nname = "demo"\n')
    (root / "lib" / "poses.mar").write_text(LIB)
    (root / "scenes" / "wave.mar").write_text(SCENE)
    assert git(root, "add", ".").returncode == 0
    assert git(root, "commit", "-qm", "first").returncode == 0
    (root / "lib" / "poses.mar").write_text(LIB.replace("x 10deg", "x 15deg"))
    (root / "scenes" / "wave.mar").write_text(SCENE.replace("then 12", "then 14"))
    (root / "lib" / "extra.mar").write_text("marionette 1\nuse std.human\npose bow for human { neck y 5deg }\n")
    assert git(root, "add", ".").returncode == 0
    assert git(root, "commit", "-qm", "second").returncode == 0
    return root


def test_git_diff_driver(repo: Path) -> None:
    run = git(repo, "-c", f"diff.marionette.command={DRIVER}", "diff", "HEAD~1", "HEAD")
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert "diff --marionette a/lib/poses.mar b/lib/poses.mar" in lines
    assert "pose arm_up: left_arm x 10deg -> 15deg" in lines
    assert "diff --marionette a/scenes/wave.mar b/scenes/wave.mar" in lines
    assert "script wave: key 2 retimed: frame 13 -> 15" in lines
    added = lines[lines.index("diff --marionette a/lib/extra.mar b/lib/extra.mar") + 1:]
    assert added[:2] == ["pose bow: added", "diff --marionette a/lib/poses.mar b/lib/poses.mar"]  # not std's classes
    assert not any(line.startswith(("@@", "+marionette", "-marionette")) for line in lines)  # no text diff


def test_git_diff_driver_against_the_working_tree_and_on_errors(repo: Path) -> None:
    wave = repo / "scenes" / "wave.mar"
    wave.write_text(wave.read_text().replace("key arm_up then 8", "key arm_up then 8 ease in"))
    run = git(repo, "-c", f"diff.marionette.command={DRIVER}", "diff")
    assert run.returncode == 0, run.stderr
    assert "script wave: key 2 ease linear -> in" in run.stdout.splitlines()
    wave.write_text(wave.read_text().replace("key rest\n}", "key nowhere\n}"))
    run = git(repo, "-c", f"diff.marionette.command={DRIVER}", "diff")
    assert run.returncode == 0, run.stderr  # git stops at an external diff that fails: fall back instead
    assert "no semantic diff (scenes/wave.mar:6: unknown pose `nowhere`); text diff:" in run.stdout  # the file itself
    assert "+  key nowhere" in run.stdout
    assert git(repo, "commit", "-qam", "broken").returncode == 0
    run = git(repo, "-c", f"diff.marionette.command={DRIVER}", "diff", "HEAD~1", "HEAD")
    assert "no semantic diff (b/scenes/wave.mar:6: unknown pose `nowhere`); text diff:" in run.stdout  # git's name


def test_revision_paths(repo: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(repo)
    status, out, err = diff(capsys, "HEAD~1:scenes/wave.mar", "HEAD:scenes/wave.mar")
    assert status == 1, err
    # The used file comes from the same revision as the scene, so its pose change shows.
    assert out.splitlines() == ["pose arm_up: left_arm x 10deg -> 15deg", "script wave: key 2 retimed: frame 13 -> 15",
                                "script wave: key 3 retimed: frame 22 -> 24"]
    monkeypatch.chdir(repo / "scenes")
    assert diff(capsys, "HEAD~1:./wave.mar", "wave.mar")[1] == out  # `./` is relative to here; a file as is
    assert diff(capsys, "HEAD:./wave.mar", "wave.mar")[:2] == (0, "")


def test_revision_errors_are_one_line(repo: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(repo)
    for side in ("nosuchrev:scenes/wave.mar", "HEAD:scenes/missing.mar", "HEAD:scenes"):
        status, out, err = diff(capsys, side, "HEAD:scenes/wave.mar")
        assert (status, out) == (2, ""), err
        assert len(err.splitlines()) == 1 and err.startswith(f"marionette: error: cannot read `{side}` from git")
    (repo / "scenes" / "wave.mar").write_text(SCENE.replace("key rest\n}", "key nowhere\n}"))
    assert git(repo, "commit", "-qam", "broken").returncode == 0
    status, out, err = diff(capsys, "HEAD~1:scenes/wave.mar", "HEAD:scenes/wave.mar")
    assert status == 2
    assert "HEAD:scenes/wave.mar:6:" in err and "marionette-diff-" not in err  # named as git names it


def test_revision_outside_a_repository(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    status, _, err = diff(capsys, "HEAD:a.mar", "HEAD:b.mar")
    assert status == 2 and len(err.splitlines()) == 1 and "not a git repository" in err


# -- --allow-outside-root -------------------------------------------------------------------------
def outside_root_repo(root: Path) -> Path:
    """A repository whose project (`show/`, with its marionette.toml) uses `../shared/poses.mar`, outside
    its root but inside the repository; the second commit changes the shared pose."""
    (root / "show").mkdir(parents=True)
    (root / "shared").mkdir()
    for args in (("init", "-q"), ("config", "user.name", "Test"), ("config", "user.email", "test@example.com")):
        assert git(root, *args).returncode == 0
    (root / ".gitattributes").write_text("*.mar diff=marionette\n")
    (root / "show" / "marionette.toml").write_text('[project]\nname = "show"\n')
    (root / "shared" / "poses.mar").write_text(LIB)
    (root / "show" / "wave.mar").write_text(SCENE.replace("../lib/poses.mar", "../shared/poses.mar"))
    assert git(root, "add", ".").returncode == 0
    assert git(root, "commit", "-qm", "first").returncode == 0
    (root / "shared" / "poses.mar").write_text(LIB.replace("x 10deg", "x 15deg"))
    (root / "show" / "wave.mar").write_text((root / "show" / "wave.mar").read_text().replace("then 12", "then 14"))
    assert git(root, "commit", "-qam", "second").returncode == 0
    return root


def test_allow_outside_root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                            capsys: pytest.CaptureFixture[str]) -> None:
    """E130's hint says to pass --allow-outside-root: `diff` takes it, for files and for REV:path."""
    repo = outside_root_repo(tmp_path / "repo")
    monkeypatch.chdir(repo)
    status, out, err = diff(capsys, "HEAD~1:show/wave.mar", "show/wave.mar")
    assert (status, out) == (2, "") and "error[E130]" in err and "pass --allow-outside-root" in err, err
    status, out, err = diff(capsys, "--allow-outside-root", "HEAD~1:show/wave.mar", "show/wave.mar")
    assert out.splitlines() == ["pose arm_up: left_arm x 10deg -> 15deg", "script wave: key 2 retimed: frame 13 -> 15",
                                "script wave: key 3 retimed: frame 22 -> 24"], err
    assert status == 1 and err == ""
    status, out, err = diff(capsys, "--allow-outside-root", "HEAD:show/wave.mar", "show/wave.mar")
    assert (status, out, err) == (0, "", "")


def test_allow_outside_root_as_git_driver(tmp_path: Path) -> None:
    repo = outside_root_repo(tmp_path / "repo")
    run = git(repo, "-c", f"diff.marionette.command={DRIVER}", "diff", "HEAD~1", "HEAD", "--", "show")
    assert run.returncode == 0, run.stderr
    assert "no semantic diff (a/show/wave.mar:2: `use \"../shared/poses.mar\"` climbs out of" in run.stdout, run.stdout
    run = git(repo, "-c", f"diff.marionette.command={DRIVER} --allow-outside-root", "diff", "HEAD~1", "HEAD", "--",
              "show")
    assert run.returncode == 0, run.stderr
    assert run.stdout.splitlines() == ["diff --marionette a/show/wave.mar b/show/wave.mar",
                                       "script wave: key 2 retimed: frame 13 -> 15",
                                       "script wave: key 3 retimed: frame 22 -> 24"], run.stdout


def test_git_diff_driver_on_a_file_past_the_source_cap(repo: Path) -> None:
    """A working-tree file over the compiler's 16 MiB cap (git hands the driver its path): one
    line saying why, read no further, where the driver read it whole; git carries on."""
    wave = repo / "scenes" / "wave.mar"
    wave.write_text(SCENE + "# " + "x" * (17 * 1024 * 1024) + "\n")
    run = git(repo, "-c", f"diff.marionette.command={DRIVER}", "diff", "HEAD", "--", "scenes/wave.mar")
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stdout + run.stderr
    assert re.search(r"marionette diff: cannot read scenes/wave\.mar: cannot read `.*wave\.mar`: it is "
                     r"17,\d{3},\d{3} bytes, more than the limit of 16,777,216", run.stdout), run.stdout[-2000:]


def test_git_diff_driver_on_a_side_that_is_a_device(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """git's seven arguments with the new side's temporary file a link to /dev/zero: refused in
    one line, not read until memory runs out."""
    (tmp_path / "old.mar").write_text(SCENE)
    (tmp_path / "zero").symlink_to("/dev/zero")
    code = main(["diff", "--git", "scenes/wave.mar", str(tmp_path / "old.mar"), "0" * 40, "100644",
                 str(tmp_path / "zero"), "0" * 40, "100644"])
    out = capsys.readouterr().out
    assert code == 0
    assert "cannot read `" in out and "it is a device, not a file" in out
