"""Where the tasks run: in this process, a local Dask cluster (`--workers N`), or an existing one
(`--cluster tcp://HOST:8786` or a scheduler file). Dask is imported here, and only for a cluster:
a run without either option never loads it (a test checks `sys.modules`).

On a cluster each task is one Dask future; a worker that dies while running it (killed, out of
memory, its machine gone) has it rescheduled on another by the scheduler, up to Dask's
`distributed.scheduler.allowed-failures` (3) times, after which it fails as KilledWorker. Tasks
are never retried for an exception: a job's own failures are Results (farm.commit.execute).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from marionette_lang.farm.commit import execute
from marionette_lang.farm.tasks import Result, Task

CONNECT_TIMEOUT = 30  # seconds to reach an existing scheduler
START_TIMEOUT = 120  # seconds for a local cluster's workers to start


@dataclass(frozen=True)
class Where:
    workers: int | None = None  # a LocalCluster of this many processes, one thread each
    cluster: str | None = None  # tcp://HOST:PORT, or the path of a scheduler file

    @property
    def in_process(self) -> bool:
        return self.workers is None and self.cluster is None

    def describe(self) -> str:
        if self.workers is not None:
            return f"{self.workers} local worker{'s' * (self.workers != 1)}"
        return f"cluster {self.cluster}" if self.cluster else "this process"


class ClusterError(Exception):
    """The cluster could not be started or reached; the message says which and why."""


Lost = Callable[[str, list[str]], None]  # a worker's address, the names of the tasks it was running


@contextlib.contextmanager
def client(where: Where):  # type: ignore[no-untyped-def]
    """A dask.distributed Client for `where` (not in process), closed with its cluster after."""
    from distributed import Client

    try:
        if where.workers is None:
            _check_reachable(where)
    except (OSError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask cluster `{where.cluster}`: {exc}") from None
    if where.workers is not None:
        cluster = local_cluster(where.workers)
        try:
            with Client(cluster, timeout=START_TIMEOUT) as connected:
                yield connected
        finally:
            cluster.close()
        return
    assert where.cluster is not None
    try:
        if where.cluster.startswith(("tcp://", "tls://", "ws://", "wss://", "ucx://", "inproc://")):
            connected = Client(where.cluster, timeout=CONNECT_TIMEOUT)
        else:
            connected = Client(scheduler_file=str(Path(where.cluster)), timeout=CONNECT_TIMEOUT)
    except (OSError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask cluster `{where.cluster}`: {exc}") from None
    with connected:
        yield connected


def local_cluster(workers: int) -> Any:
    """A LocalCluster of `workers` processes, one thread each: what `--workers N` starts, and what
    bench row 18a times. (Mesa's rasteriser limited to one thread a worker, `LP_NUM_THREADS=1`,
    changed neither the workers' CPU per frame nor the row's throughput: measured and left out.)"""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        memory_limit=0, silence_logs=logging.ERROR, timeout=START_TIMEOUT)


def _check_reachable(where: Where) -> None:
    """A scheduler file must exist; an address must answer (the Client's own error, if not)."""
    assert where.cluster is not None
    if not where.cluster.startswith(("tcp://", "tls://", "ws://", "wss://", "ucx://", "inproc://")):
        Path(where.cluster).read_text(encoding="utf-8")


def on_dask(where: Where, tasks: list[Task], lost: Lost) -> Iterator[Result]:
    """Each task's Result as it completes, the tasks run on `where`'s cluster; `lost` hears once of
    each worker that left while running tasks (they are rescheduled)."""
    from distributed import as_completed

    with client(where) as dask:
        names: dict[str, str] = {}

        def removed(event: tuple[float, dict[str, object]]) -> None:
            message = event[1]
            if message.get("action") == "remove-worker" and not message.get("expected"):
                running = message.get("processing-tasks") or {}
                lost(str(message.get("worker", "?")), [names.get(str(k), str(k)) for k in running])

        dask.subscribe_topic("all", removed)
        futures = {}
        for index, task in enumerate(tasks):
            key = f"marionette-{index:06d}-{task.name.replace(' ', '-')}"
            names[key] = task.name
            futures[dask.submit(execute, task, key=key, pure=False, retries=0)] = task
        try:
            for future in as_completed(futures):
                task = futures[future]
                try:
                    yield future.result()
                except Exception as exc:  # KilledWorker: its workers died allowed-failures times
                    why = f"{type(exc).__name__}: {exc}"
                    yield Result(task.name, task.output, "failed", "?", error=f"the cluster could not run it ({why})")
        finally:
            dask.unsubscribe_topic("all")
            for future in futures:
                future.cancel()


def in_process(tasks: list[Task]) -> Iterator[Result]:
    for task in tasks:
        yield execute(task)
