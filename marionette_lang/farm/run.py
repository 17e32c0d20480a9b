"""The client's loop: skip what the manifests say is fresh, run the rest where asked, fold each
Result into its folder's manifest, and clean up what killed workers left (docs/farm.md)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

from marionette_lang.core.outputs import remove_stale_temporaries
from marionette_lang.farm.cluster import ClusterError, Where, in_process, on_dask
from marionette_lang.farm.commit import remove_stages
from marionette_lang.farm.manifest import Busy, Manifest, locked
from marionette_lang.farm.progress import Progress, Summary
from marionette_lang.farm.tasks import Digests, Result, Task


def run_tasks(tasks: list[Task], where: Where, what: str, quiet: bool = False) -> Summary | None:
    """Run `tasks` (each output once: no two tasks may share one) and print the summary; None when
    another run holds an output folder (said on stderr)."""
    folders = sorted({t.output.parent for t in tasks})
    try:
        with locked(folders):
            return _locked_run(tasks, folders, where, what, quiet)
    except Busy as exc:
        print(f"error[E061]: {exc}; wait for it to end", file=sys.stderr)
        return None
    except ClusterError as exc:
        print(f"error: {exc} (docs/farm.md)", file=sys.stderr)
        return None


def _locked_run(tasks: list[Task], folders: list[Path], where: Where, what: str, quiet: bool) -> Summary:
    manifests = {folder: Manifest(folder) for folder in folders}
    digests = Digests()
    summary = Summary()
    pending = []
    for task in tasks:
        if manifests[task.output.parent].fresh(task, digests):
            summary.skipped.append(task.name)
        else:
            pending.append(task)
    for folder in folders:
        remove_stages(folder, everything=False)
    remove_stale_temporaries([t.output for t in pending])
    by_output = {t.output: t for t in pending}
    progress = Progress(len(pending), what)
    try:
        with _results(pending, where, progress) as results:
            for result in results:
                manifests[result.output.parent].fold(by_output[result.output], result)
                (summary.failed if result.status == "failed" else summary.done).append(result)
                progress.finished(result, quiet)
    finally:
        progress.close()
        for manifest in manifests.values():
            manifest.save()
        for folder in folders:
            remove_stages(folder, everything=True)
        remove_stale_temporaries([t.output for t in pending])
    for line in summary.lines(f"{what} ({where.describe()})"):
        print(line, file=sys.stderr)
    return summary


@contextlib.contextmanager
def _results(tasks: list[Task], where: Where, progress: Progress) -> Iterator[Iterator[Result]]:
    if not tasks or where.in_process:
        yield in_process(tasks)
        return
    results = on_dask(where, tasks, progress.lost)
    try:
        yield results
    finally:
        results.close()
