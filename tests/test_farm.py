"""The farm (issue 18, docs/farm.md): renders, solves and compiles as tasks on Dask, resumable and
exactly-once. Real processes throughout: a LocalCluster of 2 worker processes (closed after the
module), and every command run as `python -m marionette_lang` with a timeout, so nothing hangs."""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.core.take import load_take

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.mar"))
TIMEOUT = 600  # seconds for one command: the machine is small and shared
FARM = ".marionette-farm"

SCENE = """marionette 1
use std.human

pose arm_up for human {
  left_arm      x 10deg  y -20deg
  left_forearm  y -60deg
}

script move for human {
  fps 30
  key rest    then 40
  key arm_up  then 40
  key rest
}

scene hundred {
  fps 30
  frames 0..119
  figure alice : female_50 {
    at 0m 0m 0m
    play move from 0
  }
  camera front { from 3.2m 1.8m 1.3m look at 0m 0m 0.9m }
}
"""


def marionette(*argv: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    return subprocess.run([sys.executable, "-m", "marionette_lang", *map(str, argv)], capture_output=True,
                          text=True, timeout=TIMEOUT, cwd=cwd, env=env)


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A LocalCluster of 2 worker processes, one thread each; its scheduler's address."""
    from distributed import LocalCluster

    local = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                         memory_limit=0, silence_logs=logging.ERROR, timeout=120)
    try:
        yield local.scheduler_address
    finally:
        local.close(timeout=60)


def worker_pids(address: str) -> dict[str, int]:
    from distributed import Client

    with Client(address, timeout=60) as client:
        return client.run(os.getpid)


def commits(folder: Path) -> list[str]:
    """The names the commit log says were renamed into place, one entry per rename."""
    log = folder / FARM / "commits.log"
    return [line.split()[-1] for line in log.read_text().splitlines()] if log.exists() else []


def hidden_leftovers(folder: Path) -> list[str]:
    """Temporary files beside the outputs, and stage folders of the farm."""
    found = [p.name for p in folder.iterdir() if p.name.startswith(".") and ".tmp" in p.name]
    if (folder / FARM).is_dir():
        found += [p.name for p in (folder / FARM).iterdir() if p.name.startswith("stage.")]
    return found


def summary(stderr: str, what: str) -> tuple[int, int, int]:
    line = next(ln for ln in stderr.splitlines() if ln.startswith(what) and " done, " in ln)
    numbers = [int(part.split()[0]) for part in line.split(": ", 1)[1].split(", ")]
    return numbers[0], numbers[1], numbers[2]


# --- Dask only when asked for ---------------------------------------------------------------------


def test_without_workers_or_cluster_dask_is_never_imported(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    script = f"""
import sys
from marionette_lang.cli import build_parser, main
build_parser(("compile",)); build_parser(("render",)); build_parser(("solve",))
assert "marionette_lang.farm" not in sys.modules, "building the parsers imported the farm"
assert main(["compile", {str(EXAMPLES[0])!r}, "-o", {str(tmp_path / "one.usda")!r}]) == 0
assert "marionette_lang.farm" not in sys.modules, "a single compile imported the farm"
assert main(["render", {str(EXAMPLES[0])!r}, "-o", {str(tmp_path / "f.png")!r}, "--frames", "3",
             "--size", "64x48"]) == 0
assert main(["compile", *{[str(p) for p in EXAMPLES]!r}, "-o", {str(tmp_path / "out")!r}]) == 0
assert "marionette_lang.farm.run" in sys.modules
print(sorted(m for m in sys.modules if m.split(".")[0] in ("dask", "distributed")))
"""
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=TIMEOUT,
                         env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"})
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]", run.stdout
    assert summary(run.stderr, "compile") == (len(EXAMPLES), 0, 0)


# --- the same outputs as the single commands ------------------------------------------------------


def test_a_render_of_120_frames_on_two_workers_gives_the_same_bytes(tmp_path: Path) -> None:
    source = tmp_path / "hundred.mar"
    source.write_text(SCENE)
    (tmp_path / "one").mkdir()
    (tmp_path / "farm").mkdir()
    single = marionette("render", source, "-o", tmp_path / "one" / "f.####.png", "--size", "160x120")
    assert single.returncode == 0, single.stderr
    farmed = marionette("render", source, "-o", tmp_path / "farm" / "f.####.png", "--size", "160x120",
                        "--workers", "2")
    assert farmed.returncode == 0, farmed.stderr
    assert summary(farmed.stderr, "render") == (120, 0, 0)
    names = sorted(p.name for p in (tmp_path / "one").glob("f.*.png"))
    assert len(names) == 120
    assert sorted(p.name for p in (tmp_path / "farm").glob("f.*.png")) == names
    for name in names:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "farm" / name).read_bytes(), name
    assert sorted(commits(tmp_path / "farm")) == names
    assert hidden_leftovers(tmp_path / "farm") == []


def test_a_batch_compile_of_the_examples_equals_single_compiles(tmp_path: Path, cluster: str) -> None:
    (tmp_path / "single").mkdir()
    (tmp_path / "batch").mkdir()
    for example in EXAMPLES:
        run = marionette("compile", example, "-o", tmp_path / "single" / f"{example.stem}.usda")
        assert run.returncode == 0, run.stderr
    batch = marionette("compile", *EXAMPLES, "-o", tmp_path / "batch", "--cluster", cluster)
    assert batch.returncode == 0, batch.stderr
    assert summary(batch.stderr, "compile") == (len(EXAMPLES), 0, 0)
    for example in EXAMPLES:
        name = f"{example.stem}.usda"
        assert (tmp_path / "batch" / name).read_bytes() == (tmp_path / "single" / name).read_bytes(), name
    again = marionette("compile", *EXAMPLES, "-o", tmp_path / "batch", "--cluster", cluster)
    assert again.returncode == 0, again.stderr
    assert summary(again.stderr, "compile") == (0, len(EXAMPLES), 0)
    assert sorted(commits(tmp_path / "batch")) == sorted(f"{e.stem}.usda" for e in EXAMPLES)



@pytest.fixture(scope="module")
def takes(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[Path]]:
    """A project declaring `suit`, its calibrated rig, and four simulated .mtake takes."""
    from test_pipeline import save_calibrated_rig

    from marionette_lang.compiler import compile_path
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.tracking.simulator.leds import HUMAN_SEGMENTS, PER_GROUP
    from marionette_lang.tracking.simulator.simulate import simulate_frames
    from marionette_lang.tracking.wire.mtake import MtakeWriter

    root = tmp_path_factory.mktemp("farm-takes")
    save_calibrated_rig(root / "rig.json")
    leds = "".join(f"  led {' '.join(str(g * PER_GROUP + k) for k in range(PER_GROUP))} -> {seg}\n"
                   for g, seg in enumerate(HUMAN_SEGMENTS))
    (root / "suit.mar").write_text(f"""marionette 1
use std.human
tracker suit for human {{
  calibration "rig.json"
  rate 120Hz
  filter lowpass 6Hz
{leds}}}
scene walking {{
  fps 30
  frames 0..59
  figure wendy : female_50 {{ at -1.2m 0m 0m; walk {{ step 24cm speed 0.24m/s steps 2 timing even }} }}
}}
""")
    diags = Diagnostics()
    program = compile_path(root / "suit.mar", diags)
    assert program is not None, [diags.render(d) for d in diags.items]
    (root / "takes").mkdir()
    paths = []
    for k in range(4):
        data, _ = simulate_frames(program.scene("walking"), "wendy", 120.0, 0.5, False, 0.0, seed=k, seconds=0.4)
        path = root / "takes" / f"walk{k}.mtake"
        with MtakeWriter(path, {"tracker": "suit"}) as out:
            out.write_frames(data)
        paths.append(path)
    return root, paths


def test_a_batch_solve_of_four_takes_equals_four_single_solves(takes: tuple[Path, list[Path]], cluster: str,
                                                               tmp_path: Path) -> None:
    root, paths = takes
    (tmp_path / "single").mkdir()
    (tmp_path / "solved").mkdir()
    for take in paths:
        run = marionette("solve", take, "--tracker", "suit", root / "suit.mar", "-o",
                         tmp_path / "single" / f"{take.stem}.npz")
        assert run.returncode == 0, run.stderr
    batch = marionette("solve", *paths, "--tracker", "suit", root / "suit.mar", "-o", tmp_path / "solved",
                       "--cluster", cluster)
    assert batch.returncode == 0, batch.stderr
    assert summary(batch.stderr, "solve") == (4, 0, 0)
    for take in paths:
        one, many = (load_take(tmp_path / folder / f"{take.stem}.npz") for folder in ("single", "solved"))
        assert np.array_equal(one.angles, many.angles) and np.array_equal(one.root_at, many.root_at)
        assert (one.fps, one.names, one.class_name, one.source, one.meta) == (
            many.fps, many.names, many.class_name, many.source, many.meta)
    # One take changed: exactly its task runs again.
    changed = tmp_path / "takes"
    shutil.copytree(paths[0].parent, changed)
    moved = sorted(changed.glob("*.mtake"))
    first = marionette("solve", *moved, "--tracker", "suit", root / "suit.mar", "-o", tmp_path / "solved",
                       "--cluster", cluster)
    assert summary(first.stderr, "solve") == (4, 0, 0), first.stderr  # other paths: other tasks
    with open(moved[2], "ab") as handle:
        handle.write(b"")  # same bytes: still fresh
    os.utime(moved[2])
    same = marionette("solve", *moved, "--tracker", "suit", root / "suit.mar", "-o", tmp_path / "solved",
                      "--cluster", cluster)
    assert summary(same.stderr, "solve") == (0, 4, 0), same.stderr
    shutil.copyfile(moved[3], moved[2])  # walk2 now holds walk3's frames
    again = marionette("solve", *moved, "--tracker", "suit", root / "suit.mar", "-o", tmp_path / "solved",
                       "--cluster", cluster)
    assert summary(again.stderr, "solve") == (1, 3, 0), again.stderr
    assert commits(tmp_path / "solved").count("walk2.npz") == 3


# --- faults ---------------------------------------------------------------------------------------


def test_a_worker_killed_mid_render_leaves_every_frame_whole_and_written_once(tmp_path: Path, cluster: str) -> None:
    import OpenImageIO as oiio

    source = tmp_path / "hundred.mar"
    source.write_text(SCENE)
    out = tmp_path / "out"
    out.mkdir()
    pattern = out / "f.####.png"
    pids = worker_pids(cluster)
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    render = subprocess.Popen([sys.executable, "-m", "marionette_lang", "render", str(source), "-o", str(pattern),
                               "--size", "320x240", "--cluster", cluster], stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + TIMEOUT
        while len(commits(out)) < 20 and render.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert render.poll() is None, "the render ended before a worker could be killed"
        victim = sorted(pids.values())[0]
        os.kill(victim, signal.SIGKILL)
        _, stderr = render.communicate(timeout=TIMEOUT)
    finally:
        if render.poll() is None:
            render.kill()
            render.wait()
    assert render.returncode == 0, stderr
    assert summary(stderr, "render") == (120, 0, 0), stderr
    assert "was lost while running frame" in stderr, stderr
    frames = sorted(out.glob("f.*.png"))
    assert len(frames) == 120
    for frame in frames:  # each complete: OpenImageIO reads every pixel back
        image = oiio.ImageInput.open(str(frame))
        assert image is not None, frame
        pixels = image.read_image()
        image.close()
        assert pixels is not None and pixels.shape == (240, 320, 3), frame
    logged = commits(out)
    assert sorted(logged) == [f.name for f in frames], "a frame was committed twice, or not at all"
    manifest = json.loads((out / ".marionette-farm.json").read_text())["tasks"]
    for frame in frames:  # the file in place is the one committed: its inode is the manifest's
        assert manifest[frame.name]["stamp"][0] == frame.stat().st_ino
    assert hidden_leftovers(out) == []
    assert victim not in worker_pids(cluster).values()  # the nanny started a new process

    inodes = {f.name: f.stat().st_ino for f in frames}
    second = marionette("render", source, "-o", pattern, "--size", "320x240", "--cluster", cluster)
    assert second.returncode == 0, second.stderr
    assert summary(second.stderr, "render") == (0, 120, 0)
    assert commits(out) == logged and {f.name: f.stat().st_ino for f in frames} == inodes

    # Outputs lost or replaced since: exactly those frames are drawn again.
    (out / "f.0007.png").unlink()
    (out / "f.0100.png").write_bytes(b"not a frame")
    third = marionette("render", source, "-o", pattern, "--size", "320x240", "--cluster", cluster)
    assert summary(third.stderr, "render") == (2, 118, 0), third.stderr
    assert sorted(commits(out)[len(logged):]) == ["f.0007.png", "f.0100.png"]
    assert (out / "f.0100.png").read_bytes()[:4] == b"\x89PNG"


LIB = """marionette 1
use std.human
pose lift for human { left_arm x 20deg }
script raise for human {
  fps 30
  key rest then 10
  key lift
}
"""


def scene_using(name: str, lib: bool) -> str:
    head = "marionette 1\nuse std.human\n" + ("use \"lib.mar\"\n" if lib else "")
    motion = "play raise from 0" if lib else ""
    return f"""{head}
scene {name} {{
  fps 30
  frames 0..9
  figure f : female_50 {{ at 0m 0m 0m; {motion} }}
}}
"""


def test_a_changed_use_reruns_exactly_the_scenes_that_use_it(tmp_path: Path, cluster: str) -> None:
    (tmp_path / "lib.mar").write_text(LIB)
    (tmp_path / "a.mar").write_text(scene_using("a", True))
    (tmp_path / "b.mar").write_text(scene_using("b", True))
    (tmp_path / "c.mar").write_text(scene_using("c", False))
    (tmp_path / "out").mkdir()
    files = [tmp_path / f"{n}.mar" for n in "abc"]
    first = marionette("compile", *files, "-o", tmp_path / "out", "--cluster", cluster)
    assert summary(first.stderr, "compile") == (3, 0, 0), first.stderr
    (tmp_path / "lib.mar").write_text(LIB.replace("20deg", "30deg"))
    second = marionette("compile", *files, "-o", tmp_path / "out", "--cluster", cluster)
    assert summary(second.stderr, "compile") == (2, 1, 0), second.stderr
    assert sorted(commits(tmp_path / "out")) == ["a.usda", "a.usda", "b.usda", "b.usda", "c.usda"]
    options = marionette("compile", *files, "-o", tmp_path / "out", "--clamp", "--cluster", cluster)
    assert summary(options.stderr, "compile") == (3, 0, 0), options.stderr


def test_a_failing_task_is_reported_once_with_its_diagnostic(tmp_path: Path, cluster: str) -> None:
    (tmp_path / "good.mar").write_text(scene_using("good", False))
    (tmp_path / "bad.mar").write_text(scene_using("bad", False).replace("female_50", "nobody_50"))
    (tmp_path / "out").mkdir()
    run = marionette("compile", tmp_path / "good.mar", tmp_path / "bad.mar", "-o", tmp_path / "out",
                     "--cluster", cluster)
    assert run.returncode == 1
    assert summary(run.stderr, "compile") == (1, 0, 1)
    live = [ln for ln in run.stderr.splitlines() if "bad.mar: failed on" in ln]
    assert len(live) == 1, run.stderr
    assert "failed: " + str(tmp_path / "bad.mar") in run.stderr and "nobody_50" in run.stderr
    assert not (tmp_path / "out" / "bad.usda").exists()
    again = marionette("compile", tmp_path / "good.mar", tmp_path / "bad.mar", "-o", tmp_path / "out",
                       "--cluster", cluster)
    assert summary(again.stderr, "compile") == (0, 1, 1)  # a failure is not done: it runs again


# --- the commit protocol, on its own ----------------------------------------------------------------


def test_a_retry_finds_the_commit_and_writes_nothing(tmp_path: Path) -> None:
    from marionette_lang.farm.commit import execute, farm_folder, record_path
    from marionette_lang.farm.jobs.compile import compile_tasks

    source = tmp_path / "one.mar"
    source.write_text(scene_using("one", False))
    (task,) = compile_tasks([source], [tmp_path / "one.usda"], None, False, False, (None, None, False))
    first = execute(task)
    assert first.status == "done", first.error
    inode = task.output.stat().st_ino
    assert str(source) in first.inputs and any(p.endswith("human.mar") for p in first.inputs)
    retry = execute(task)  # the worker died after its rename, before the client heard
    assert retry.status == "committed" and task.output.stat().st_ino == inode
    assert commits(tmp_path) == ["one.usda"]
    # Died between its record and its rename: the retry completes that commit, writing nothing.
    record = json.loads(record_path(task.output).read_text())
    staged = farm_folder(task.output) / record["staged"]
    staged.parent.mkdir()
    os.replace(task.output, staged)
    completed = execute(task)
    assert completed.status == "committed" and task.output.stat().st_ino == inode
    assert commits(tmp_path) == ["one.usda", "one.usda"]
    assert (tmp_path / FARM / "commits.log").read_text().split("\n")[1].split()[2] == "completed"
    source.write_text(scene_using("one", False).replace("0..9", "0..19"))  # new inputs: a new commit
    assert execute(task).status == "done" and task.output.stat().st_ino != inode
