"""Row (18a), issue 18: rendering 240 frames of a 100,000-point cloud at 640x480 on a farm of 2 local
workers against one process, in the same run.

Subject: `marionette render ... --cluster ADDRESS`'s path (marionette_lang.farm): the 240 frame
tasks of a fresh output folder run on a LocalCluster of 2 worker processes (one thread each)
started before the timing, as a farm is; each worker compiles the scene from the shared source
and keeps its plotter for the next frame, and every frame is committed through the farm's
record, rename and manifest. Workers are warmed first, untimed, by 4 frames into another folder
(their imports); each timed round is another folder's render, so both workers compile it anew.

Baseline: the same render in this one process, as `marionette render` runs it today: compile,
plan, `preview.render.execute` (one plotter, 240 frames drawn and written).

The two alternate, round after round; the ratio is baseline time / subject time, the farm's
throughput over one process's. Target: at least 1.6x on a 2-core machine. Also reported: the
scheduler's overhead per task (no-op tasks through the same cluster, all at once and one at a
time) and the cluster's start-up.
"""

from __future__ import annotations

import os
import shutil
import statistics
import time
from pathlib import Path

from bench.render_fps import SOURCE as CLOUD_SOURCE
from bench.timing import Row, Timing, fmt_s, work_dir

WIDTH, HEIGHT = 640, 480
FRAMES = 240
ROUNDS = 2
TARGET = 1.6
NOOPS = 1000
SOURCE = CLOUD_SOURCE.replace("frames 0..59", f"frames 0..{FRAMES - 1}")
assert SOURCE != CLOUD_SOURCE


def _noop(x: int) -> int:
    return x


def _cpu() -> float:
    """This process's CPU seconds, all its threads (a worker's, through client.run)."""
    return time.process_time()


def _fresh(folder: Path) -> Path:
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def _plan(path: Path, out: Path):  # type: ignore[no-untyped-def]
    from marionette_lang.compiler import load_program
    from marionette_lang.core.diagnostics import Diagnostics
    from marionette_lang.core.inputs import recorded_inputs
    from marionette_lang.preview.render import RenderOptions, plan
    from marionette_lang.tracking import RECORDINGS

    diags = Diagnostics()
    options = RenderOptions(str(out / "f.####.png"), size=f"{WIDTH}x{HEIGHT}", style="cloud")
    with recorded_inputs() as inputs:
        loaded = load_program(path, diags, recordings=RECORDINGS)
    assert loaded is not None, [diags.render(d) for d in diags.items]
    checked = plan(loaded[1], options, diags)
    assert checked is not None, [diags.render(d) for d in diags.items]
    return checked, options, inputs


def run() -> Row:
    from distributed import Client

    from marionette_lang.farm.cluster import Where, local_cluster
    from marionette_lang.farm.jobs.render import frame_tasks
    from marionette_lang.farm.run import run_tasks
    from marionette_lang.preview.render import execute

    work = work_dir("farm_render")
    path = work / "cloud240.mar"
    if not path.exists() or path.read_text(encoding="utf-8") != SOURCE:
        path.write_text(SOURCE, encoding="utf-8")
    limits = (False, None, None, False)

    start = time.perf_counter()
    cluster = local_cluster(2)
    started = time.perf_counter() - start
    try:
        where = Where(cluster=cluster.scheduler_address)
        # Warm-up, untimed: each worker imports the renderer and draws.
        checked, options, inputs = _plan(path, _fresh(work / "warm"))
        warm = frame_tasks(checked, path, options, limits, inputs)[:4]
        assert run_tasks(warm, where, "warm-up", quiet=True) is not None

        def one_process() -> None:
            checked, _, _ = _plan(path, _fresh(work / "single"))
            assert execute(checked) == 0

        def farm() -> None:
            checked, options, inputs = _plan(path, _fresh(work / "farm"))
            summary = run_tasks(frame_tasks(checked, path, options, limits, inputs), where, "render", quiet=True)
            assert summary is not None and len(summary.done) == FRAMES and not summary.failed

        baseline_s, subject_s = [], []
        cpu: dict[str, list[float]] = {"one": [], "workers": [], "client": []}
        with Client(cluster.scheduler_address, timeout=60) as watcher:
            for _ in range(ROUNDS):
                for fn, samples in ((one_process, baseline_s), (farm, subject_s)):
                    workers0, here0 = sum(watcher.run(_cpu).values()), time.process_time()
                    t0 = time.perf_counter()
                    fn()
                    samples.append(time.perf_counter() - t0)
                    here = time.process_time() - here0
                    if fn is one_process:
                        cpu["one"].append(here)
                    else:
                        cpu["workers"].append(sum(watcher.run(_cpu).values()) - workers0)
                        cpu["client"].append(here)

        # The same bytes, frame by frame (the last round of each).
        names = sorted(p.name for p in (work / "single").glob("f.*.png"))
        assert len(names) == FRAMES
        same = all((work / "single" / n).read_bytes() == (work / "farm" / n).read_bytes() for n in names)
        assert same, "the farm's frames differ from one process's"

        with Client(cluster.scheduler_address, timeout=60) as client:
            pids = client.run(os.getpid)
            t0 = time.perf_counter()
            client.gather(client.map(_noop, range(NOOPS), pure=False))
            bulk = (time.perf_counter() - t0) / NOOPS
            latency = []
            for k in range(50):
                t0 = time.perf_counter()
                client.submit(_noop, k, pure=False).result()
                latency.append(time.perf_counter() - t0)
    finally:
        cluster.close(timeout=60)

    subject_t, baseline_t = Timing(tuple(subject_s)), Timing(tuple(baseline_s))
    ratio = baseline_t.median / subject_t.median
    latency.sort()
    load = os.getloadavg()
    details = [
        f"Scene: bench (3c)'s 100,000-point cloud figure over {FRAMES} frames, {WIDTH}x{HEIGHT} PNG, "
        f"`--style cloud`; {ROUNDS} rounds, one process and the farm alternating.",
        f"One process (compile + plan + execute): median {fmt_s(baseline_t.median)}, "
        f"{FRAMES / baseline_t.median:.1f} frames/s (rounds {', '.join(fmt_s(s) for s in baseline_s)}).",
        f"Farm, 2 local workers (pids {sorted(pids.values())}): median {fmt_s(subject_t.median)}, "
        f"{FRAMES / subject_t.median:.1f} frames/s (rounds {', '.join(fmt_s(s) for s in subject_s)}), "
        "each round compiling the scene on both workers and committing every frame (record, rename, manifest).",
        f"Throughput: {ratio:.2f}x one process's (target >= {TARGET}x).",
        f"Scheduler overhead per task: {fmt_s(bulk)} a no-op task when {NOOPS:,} are submitted at once "
        f"(throughput of the scheduler and 2 workers), {fmt_s(latency[len(latency) // 2])} median round trip "
        f"of one task submitted alone (client -> scheduler -> worker -> client).",
        "CPU per frame (all threads, medians of the rounds): one process "
        f"{fmt_s(statistics.median(cpu['one']) / FRAMES)}; the farm's 2 workers "
        f"{fmt_s(statistics.median(cpu['workers']) / FRAMES)} and its client and scheduler "
        f"{fmt_s(statistics.median(cpu['client']) / FRAMES)} (on a machine this loaded, CPU is shared "
        "per runnable thread: one process's BLAS and rasteriser threads can draw as large a share as two "
        "single-threaded workers).",
        f"Not timed: the LocalCluster's start-up, {fmt_s(started)}, and the workers' first imports (warm-up).",
        "Checked: the farm's 240 frames are byte for byte those of one process.",
        f"Load average at the end of the row: {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f} on "
        f"{os.cpu_count()} cores (shared with other work: throughput ratios on a loaded machine understate "
        "the farm).",
    ]
    return Row("18a", f"farm render, {FRAMES} frames of a {100_000:,}-point cloud at {WIDTH}x{HEIGHT}",
               "2 local Dask workers (farm)", "one process (render today)", subject_t, baseline_t,
               "one process / farm", ratio, f">= {TARGET}x", ratio >= TARGET, details)


if __name__ == "__main__":
    row = run()
    print(f"({row.key}) {row.title}: {fmt_s(row.subject_time.median)} vs {fmt_s(row.baseline_time.median)}, "
          f"{row.ratio:.2f}x: {row.verdict}")
    print("\n".join(row.details))
