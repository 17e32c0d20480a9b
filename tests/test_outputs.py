"""Outputs (issue 13, item 4): no command writes over its own input, a read-only target needs
--force, SIGTERM cleans up as Ctrl-C does, and what a SIGKILL leaves the next run removes.

Run for real: the refusals through `cli.main` on real files, symlinks and read-only modes; the
signals against a `marionette compile` subprocess of a scene big enough to be caught writing.
"""

from __future__ import annotations

import os
import re
import signal
import stat
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import pytest

from marionette_lang.cli import COMMANDS, main
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.outputs import check_targets, stale_temporaries, temp_prefix, write_atomic

ROOT = Path(__file__).resolve().parent.parent
SCENE = "use std.human\nscene s { frames 0..1; figure ada : female_50 { } }\n"
# Baked points of a 3,000-point cloud over 300 frames: a .usda of some 70 MB, seconds to write.
BIG = """use std.human
pose arm_up for human { left_arm x 10deg y -20deg; left_forearm y -60deg }
script wave for human { fps 30; key rest then 12; key arm_up then 12; key rest }
scene big {
  fps 30
  frames 0..299
  style cloud { points 3000 seed 7 }
  figure alice : female_50 { play wave from 0 }
}
"""
BVH = """HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0 0 0 0
0 1 0 0 0 0 0 10 0
"""
PATIENCE = 300.0  # seconds: hang guards only, on two shared cores
TEMP = re.compile(r"\..*\.[0-9]+\..*\.tmp.*")


def temporaries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if TEMP.fullmatch(p.name))


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file's bytes and mode, to show a refused run changed nothing."""
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mode) for p in sorted(folder.rglob("*"))
            if p.is_file()}


def read_only(path: Path) -> None:
    path.chmod(stat.S_IMODE(path.stat().st_mode) & ~0o222)


def run(folder: Path, *argv: str) -> int:
    """`marionette ARGV` in `folder`, in this process (cli.main, as the installed command runs it)."""
    old = Path.cwd()
    os.chdir(folder)
    try:
        return main(list(argv))
    finally:
        os.chdir(old)


# --- An output that is the input ------------------------------------------------------------------

# (files to make, the command line): every command that writes, each naming its own input as output.
SELF = {
    "compile": ({"self.usda": SCENE}, ["compile", "self.usda"]),
    "compile -o": ({"main.mar": SCENE}, ["compile", "main.mar", "-o", "./main.mar.usda"]),
    "render": ({"shot.png": SCENE}, ["render", "shot.png", "-o", "shot.png", "--frames", "0..0", "--size", "8x8"]),
    "import bvh": ({"walk.npz": BVH}, ["import", "bvh", "walk.npz", "-o", "walk.mar"]),
    "import c3d": ({"take.npz": "not read"}, ["import", "c3d", "take.npz"]),
    "export bvh": ({"scene.bvh": SCENE}, ["export", "bvh", "scene.bvh"]),
    "solve take": ({"take.npz": "not read", "main.mar": SCENE},
                   ["solve", "take.npz", "--tracker", "suit", "main.mar", "-o", "take.npz"]),
    "solve file": ({"main.npz": SCENE, "t.mtake": "not read"},
                   ["solve", "t.mtake", "--tracker", "suit", "main.npz", "-o", "main.npz"]),
    "simulate --truth": ({"s.npz": SCENE}, ["simulate", "s.npz", "--port", "/no/such/port", "--truth", "s.npz"]),
    "calibrate": ({"grid.json": "not read"}, ["calibrate", "grid.json", "-o", "grid.json"]),
}


@pytest.mark.parametrize("case", SELF)
def test_no_command_writes_over_its_input(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files, argv = SELF[case]
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    if case == "compile -o":  # the input under another name: a symlink to it
        (tmp_path / "main.mar.usda").symlink_to("main.mar")
    before = snapshot(tmp_path)
    assert run(tmp_path, *argv) == 1
    err = capsys.readouterr().err
    assert "error[E069]: cannot write" in err and "Traceback" not in err, err
    assert snapshot(tmp_path) == before  # the source untouched, nothing else written
    assert run(tmp_path, *argv, "--force") == 1  # --force is for read-only targets, never for this
    assert "error[E069]" in capsys.readouterr().err
    assert snapshot(tmp_path) == before


def test_a_hard_link_to_the_input_is_the_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "main.mar").write_text(SCENE)
    os.link(tmp_path / "main.mar", tmp_path / "main.usda")
    assert run(tmp_path, "compile", "main.mar") == 1
    err = capsys.readouterr().err
    assert "error[E069]: cannot write `main.usda`: it is the input `main.mar` under another name" in err, err
    assert (tmp_path / "main.mar").read_text() == SCENE


# --- A read-only target ---------------------------------------------------------------------------


# (files to make, the target made read-only, the command line, the status with --force: None where
# the inputs are not real enough to get past; simulate writes the truth, then fails to open the port).
READ_ONLY = {
    "compile": ({"main.mar": SCENE}, "main.usda", ["compile", "main.mar"], 0),
    "render": ({"main.mar": SCENE}, "f.0.png", ["render", "main.mar", "-o", "f.#.png", "--frames", "0..0",
                                                 "--size", "8x8"], 0),
    "import bvh (the take)": ({"walk.bvh": BVH}, "walk.npz", ["import", "bvh", "walk.bvh"], 0),
    "import c3d": ({"take.c3d": "not read"}, "take.npz", ["import", "c3d", "take.c3d"], None),
    "export bvh": ({"main.mar": SCENE}, "main.bvh", ["export", "bvh", "main.mar"], 0),
    "solve": ({"main.mar": SCENE, "t.mtake": "not read"}, "out.npz",
              ["solve", "t.mtake", "--tracker", "suit", "main.mar", "-o", "out.npz"], None),
    "simulate --truth": ({}, "truth.npz", ["simulate", "--grid", "--cycles", "1", "--port", "/no/such/port",
                                           "--truth", "truth.npz"], 2),
    "calibrate": ({"grid.mtake": "not read"}, "rig.json", ["calibrate", "grid.mtake", "-o", "rig.json"], None),
}


@pytest.mark.parametrize("case", READ_ONLY)
def test_a_read_only_target_needs_force(case: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files, target, argv, expected = READ_ONLY[case]
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    (tmp_path / target).write_text("the old output\n")
    read_only(tmp_path / target)
    before = snapshot(tmp_path)
    assert run(tmp_path, *argv) == 1
    err = capsys.readouterr().err
    assert f"error[E061]: cannot write `{target}`: it exists and is read-only" in err, err
    assert "hint: pass --force to replace it" in err and "Traceback" not in err, err
    assert snapshot(tmp_path) == before
    status = run(tmp_path, *argv, "--force")  # may fail on the inputs after, never on the target
    err = capsys.readouterr().err
    assert "E061" not in err and "Traceback" not in err, err
    if expected is not None:
        assert status == expected, err
        assert (tmp_path / target).read_bytes() != b"the old output\n"
        assert temporaries(tmp_path) == []


def test_new_refuses_a_read_only_empty_folder_without_force(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "show").mkdir()
    read_only(tmp_path / "show")
    assert main(["new", "show", "--in", str(tmp_path)]) == 1
    assert "error[E061]" in capsys.readouterr().err and list((tmp_path / "show").iterdir()) == []
    assert main(["new", "show", "--in", str(tmp_path), "--force"]) == 0
    assert (tmp_path / "show" / "scenes" / "main.mar").is_file()


def test_a_writable_target_is_replaced_as_before(tmp_path: Path) -> None:
    (tmp_path / "main.mar").write_text(SCENE)
    (tmp_path / "main.usda").write_text("old")
    assert run(tmp_path, "compile", "main.mar") == 0
    assert (tmp_path / "main.usda").read_text().startswith("#usda 1.0")


@pytest.mark.parametrize("command", ["compile", "render", "import bvh", "import c3d", "export bvh", "solve",
                                     "simulate", "calibrate", "new"])
def test_every_writing_command_takes_force(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert set(command.split()[:1]) <= set(COMMANDS)
    assert main([*command.split(), "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--force replace an output that is read-only (an input is never replaced)" in text, text


# --- Signals --------------------------------------------------------------------------------------


def _compile(folder: Path, out: str = "big.usda", source: str = "big.mar") -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "marionette_lang", "compile", source, "--bake", "-o", out],
                            cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _caught(child: subprocess.Popen[str], folder: Path, writing: Callable[[list[str]], bool]) -> list[str]:
    """Poll until `writing(temporaries)` holds (the child is caught mid-write): those temporaries."""
    deadline = time.monotonic() + PATIENCE
    while time.monotonic() < deadline:
        found = temporaries(folder)
        if writing(found):
            return found
        if child.poll() is not None:
            pytest.fail(f"the compile ended (status {child.returncode}) before it was caught writing: "
                        f"{child.stderr.read() if child.stderr else ''}")
        time.sleep(0.01)
    child.kill()
    pytest.fail("the compile never started writing")


def _ours(names: list[str]) -> bool:
    return any(n.endswith(".tmp.usda") for n in names)


def _pxr_saving(names: list[str]) -> bool:
    """USD's own temporary file of the save (`.big.usda.PID.N.tmp.XXXXXX`) is there: the layer is being written."""
    return any(not n.endswith(".tmp.usda") for n in names)


@pytest.fixture
def big(tmp_path: Path) -> Path:
    (tmp_path / "big.mar").write_text(BIG)
    (tmp_path / "big.usda").write_text("the old output\n")
    return tmp_path


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
@pytest.mark.parametrize("moment", [_ours, _pxr_saving], ids=["building", "saving"])
def test_a_signal_mid_write_leaves_the_old_output_and_no_temporary_file(
        big: Path, sig: signal.Signals, status: int, moment: Callable[[list[str]], bool]) -> None:
    for _attempt in range(3):
        child = _compile(big)
        try:
            caught = _caught(child, big, moment)
            child.send_signal(sig)
            _, err = child.communicate(timeout=PATIENCE)
        finally:
            if child.poll() is None:
                child.kill()
        # Caught in the compile's last instants (a loaded host can hold this test past them), the
        # signal lands after the rename: a finished compile, which tests nothing. Try again; a
        # compile that ignored the signal would finish every time and fail below.
        if child.returncode != 0:
            break
        (big / "big.usda").write_text("the old output\n")
    assert caught and child.returncode == status, (caught, child.returncode, err)
    assert "Traceback" not in err, err
    assert temporaries(big) == []
    assert (big / "big.usda").read_text() == "the old output\n"


def test_the_next_write_removes_what_a_sigkill_left(big: Path) -> None:
    child = _compile(big)
    try:
        left = _caught(child, big, _pxr_saving)
        child.kill()
        child.communicate(timeout=PATIENCE)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    left = temporaries(big)
    assert left and all(name.startswith(f".big.usda.{child.pid}.") for name in left), left
    assert (big / "big.usda").read_text() == "the old output\n"
    # Another output's leftovers stay: only the files of what a run writes are its to clear.
    other = big / f".other.usda.{child.pid}.0.tmp.usda"
    other.write_text("")
    (big / "small.mar").write_text(SCENE)
    assert run(big, "compile", "small.mar", "-o", "big.usda") == 0
    assert temporaries(big) == [other.name]
    assert (big / "big.usda").read_text().startswith("#usda 1.0")


# --- Stale temporary files: the rule --------------------------------------------------------------


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait(timeout=PATIENCE)
    return child.pid


def test_only_a_dead_writers_temporaries_are_stale(tmp_path: Path) -> None:
    out = tmp_path / "scene.usda"
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    try:
        dead = _dead_pid()
        names = {
            f".scene.usda.{dead}.0.tmp.usda": True,  # the USD writer's
            f".scene.usda.{dead}.0.tmp.Ab3dE9": True,  # USD's own, during a save
            f".scene.usda.{dead}.k2j_x9q1.tmp": True,  # write_atomic's
            f".scene.usda.{live.pid}.0.tmp.usda": False,  # a writer still running
            f"{temp_prefix(out)}0.tmp.usda": False,  # this process's own
            f".scene.usdc.{dead}.0.tmp.usdc": False,  # another output's
            f".scene.usda.{dead}.0.tmp.usda.keep": False,  # not a temporary file's name
            f"scene.usda.{dead}.0.tmp.usda": False,  # not hidden
        }
        for name in names:
            (tmp_path / name).write_text("")
        (tmp_path / f".scene.usda.{dead}.1.tmp.usda").mkdir()  # a folder is never removed
        assert sorted(p.name for p in stale_temporaries([out])) == sorted(n for n, stale in names.items() if stale)
        diags = Diagnostics()
        assert check_targets([out], [], False, diags) and not diags.items
        assert {p.name for p in tmp_path.iterdir()} == \
            {n for n, stale in names.items() if not stale} | {f".scene.usda.{dead}.1.tmp.usda"}
    finally:
        live.kill()
        live.wait(timeout=PATIENCE)


def test_a_refused_run_removes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "main.mar").write_text(SCENE)
    (tmp_path / "main.usda").write_text("old")
    read_only(tmp_path / "main.usda")
    stale = tmp_path / f".main.usda.{_dead_pid()}.0.tmp.usda"
    stale.write_text("")
    assert run(tmp_path, "compile", "main.mar") == 1
    assert stale.exists()
    capsys.readouterr()


def test_atomic_writes_name_their_writer(tmp_path: Path) -> None:
    """write_atomic's temporary file carries this process's pid, which the next run reads."""
    target = tmp_path / "rig.json"
    seen: list[str] = []

    def write(handle: BinaryIO) -> None:
        seen.extend(temporaries(tmp_path))
        handle.write(b"{}")

    write_atomic(target, write)
    assert target.read_text() == "{}" and temporaries(tmp_path) == []
    [name] = seen
    assert name.startswith(f".rig.json.{os.getpid()}.") and name.endswith(".tmp"), name
