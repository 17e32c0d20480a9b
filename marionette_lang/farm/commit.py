"""A task on a worker: the output staged, recorded, then committed by one rename.

The farm's folder `.marionette-farm/` beside the outputs holds, per output NAME:

- `stage.HOST.PID.XXXXXXXX/NAME`: where the job writes the output (under its own name, so a
  writer's own atomic temporary file and anything that reads the name back see what the single
  command sees);
- `NAME.json`: the commit record, written atomically before the rename: the task's fingerprint,
  the digest of every input file it read, and the (inode, size, mtime_ns) of the staged file;
- `commits.log`: one line appended per rename, the audit trail of "written once".

The rename of the staged file onto the output is the commit. A retry of the task (its worker
was killed) first reads the record: when the fingerprint and every input's digest still match
and the output is the recorded inode, the output is committed already and nothing is written;
when the record's staged file still exists (the worker died between record and rename), renaming
it completes the commit without writing again. Otherwise the task runs afresh. Only the client
writes the manifest (farm.manifest), and it removes the records it has folded in and the stages
of dead workers (`remove_stages`).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time
import traceback
from pathlib import Path

from marionette_lang.core.inputs import recorded_inputs
from marionette_lang.core.outputs import write_text_atomic
from marionette_lang.farm.tasks import Digests, Result, Task, TaskFailed, stamp, worker_name

FOLDER = ".marionette-farm"
LOG = "commits.log"


def farm_folder(output: Path) -> Path:
    return output.parent / FOLDER


def record_path(output: Path) -> Path:
    return farm_folder(output) / f"{output.name}.json"


def execute(task: Task) -> Result:
    """Run `task` here and commit its output; every failure of its inputs is a `failed` Result,
    and a bug is one too, with its traceback (a worker's exception would otherwise be retried)."""
    try:
        earlier = _committed_earlier(task)
        if earlier is not None:
            return earlier
        return _run(task)
    except TaskFailed as exc:
        return Result(task.name, task.output, "failed", worker_name(), error=str(exc))
    except Exception:
        return Result(task.name, task.output, "failed", worker_name(),
                      error=f"internal error (a bug in marionette_lang):\n{traceback.format_exc()}")


def _run(task: Task) -> Result:
    folder = farm_folder(task.output)
    folder.mkdir(exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f"stage.{socket.gethostname()}.{os.getpid()}.", dir=folder))
    staged = stage / task.output.name
    try:
        with recorded_inputs() as opened:
            outcome = task.job(staged)
        inputs = Digests().all(set(map(str, task.inputs)) | set(map(str, opened | outcome.inputs)))
        staged_stamp = stamp(staged)
        if staged_stamp is None:
            raise TaskFailed(f"the job wrote no `{task.output.name}`")
        write_text_atomic(record_path(task.output), json.dumps(
            {"fingerprint": task.fingerprint, "inputs": inputs, "stamp": staged_stamp,
             "staged": str(staged.relative_to(folder))}, indent=1))
        os.replace(staged, task.output)  # the commit
        _log(task.output, "wrote")
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return Result(task.name, task.output, "done", worker_name(), inputs, staged_stamp, outcome.notes)


def _committed_earlier(task: Task) -> Result | None:
    """The Result of an earlier attempt's commit for the same inputs, completed if it stopped
    between its record and its rename; None when the task must run."""
    try:
        record = json.loads(record_path(task.output).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("fingerprint") != task.fingerprint:
        return None
    inputs, recorded = record.get("inputs"), record.get("stamp")
    if not isinstance(inputs, dict) or not isinstance(recorded, list) or not Digests().unchanged(inputs):
        return None
    wanted = tuple(recorded)
    if stamp(task.output) != wanted:
        staged = farm_folder(task.output) / str(record.get("staged", ""))
        if stamp(staged) != wanted:
            return None
        os.replace(staged, task.output)  # the earlier attempt's commit, completed: its bytes, written once
        _log(task.output, "completed")
        shutil.rmtree(staged.parent, ignore_errors=True)
    return Result(task.name, task.output, "committed", worker_name(), dict(inputs), wanted,
                  (f"{task.output}: already committed for these inputs",))


def _log(output: Path, what: str) -> None:
    """One line per rename onto an output (O_APPEND: lines of concurrent workers do not mix)."""
    line = f"{time.time():.6f} {worker_name()} {what} {output.name}\n".encode()
    fd = os.open(farm_folder(output) / LOG, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)
    try:
        os.write(fd, line)
    finally:
        os.close(fd)


def _running_here(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


def remove_stages(folder: Path, everything: bool) -> int:
    """Remove the stage folders in `folder/.marionette-farm` of workers of this host that are no
    longer running, or all of them (`everything`: when no task is running, at the end of a run);
    how many were removed."""
    removed = 0
    host = socket.gethostname()
    try:
        entries = list(os.scandir(folder / FOLDER))
    except OSError:
        return 0
    for entry in entries:
        parts = entry.name.split(".")
        if not entry.name.startswith("stage.") or len(parts) < 4 or not entry.is_dir(follow_symlinks=False):
            continue
        pid_text, entry_host = parts[-2], ".".join(parts[1:-2])
        stale = everything or (entry_host == host and pid_text.isdigit() and not _running_here(int(pid_text)))
        if stale:
            shutil.rmtree(entry.path, ignore_errors=True)
            removed += 1
    return removed
