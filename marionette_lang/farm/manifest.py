"""The client's record of what is done, one `.marionette-farm.json` per output folder.

An entry per output NAME: the fingerprint of its task (options, identity, package version), the
digest of every input file the task read, and the (inode, size, mtime_ns) of the output it
committed. A task is fresh, and skipped, while all three still hold: re-running the same command
does nothing, and a changed input, option or version, or an output deleted or replaced since,
makes exactly those tasks run again. Only the client writes it, atomically (temporary file and
rename, core.outputs), after folding in the results; the workers' commit records it has folded
in are then removed (farm.commit).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path

from marionette_lang.core.outputs import write_text_atomic
from marionette_lang.farm.commit import FOLDER, record_path
from marionette_lang.farm.tasks import Digests, Result, Task, stamp

NAME = ".marionette-farm.json"
FORMAT = "marionette-farm-manifest"
VERSION = 1


class Busy(Exception):
    """Another run holds the folder's lock."""


class Manifest:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.path = folder / NAME
        self.entries: dict[str, dict[str, object]] = {}
        self._folded: list[Path] = []
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return  # none yet, or unreadable: every task runs, and the manifest is written anew
        if isinstance(data, dict) and data.get("format") == FORMAT and isinstance(data.get("tasks"), dict):
            self.entries = {k: v for k, v in data["tasks"].items() if isinstance(v, dict)}

    def fresh(self, task: Task, digests: Digests) -> bool:
        entry = self.entries.get(task.output.name)
        if entry is None or entry.get("fingerprint") != task.fingerprint:
            return False
        inputs, recorded = entry.get("inputs"), entry.get("stamp")
        if not isinstance(inputs, dict) or not isinstance(recorded, list):
            return False
        return stamp(task.output) == tuple(recorded) and digests.unchanged(inputs)

    def fold(self, task: Task, result: Result) -> None:
        if result.status == "failed" or result.stamp is None:
            self.entries.pop(task.output.name, None)
            return
        self.entries[task.output.name] = {"task": task.name, "fingerprint": task.fingerprint,
                                          "inputs": result.inputs, "stamp": list(result.stamp)}
        self._folded.append(record_path(task.output))

    def save(self) -> None:
        text = json.dumps({"format": FORMAT, "version": VERSION, "tasks": dict(sorted(self.entries.items()))},
                          indent=1)
        write_text_atomic(self.path, text + "\n")
        for record in self._folded:
            record.unlink(missing_ok=True)
        self._folded.clear()


@contextlib.contextmanager
def locked(folders: list[Path]) -> Iterator[None]:
    """Hold each folder's `.marionette-farm/lock` for the run: two runs into one folder would each
    believe their manifest; the second is refused (Busy) instead."""
    handles = []
    try:
        for folder in sorted(set(folders)):
            (folder / FOLDER).mkdir(exist_ok=True)
            fd = os.open(folder / FOLDER / "lock", os.O_RDWR | os.O_CREAT, 0o666)
            handles.append(fd)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise Busy(f"another run is writing into `{folder}`") from None
        yield
    finally:
        for fd in handles:
            os.close(fd)
