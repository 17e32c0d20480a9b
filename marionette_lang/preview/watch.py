"""`preview --watch`: a background thread that notices saves and recompiles.

The thread never touches VTK. It watches the *folders* of the files a program loaded (not the
files), so editors that save by writing a new file and renaming it over the old one are still
seen, and it keeps only events about those files. On a change it calls `on_change`, which
compiles and queues the result for the GUI thread; `on_change` returns the files the new
compile loaded, so a `use` added or dropped is watched or forgotten from then on.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from pathlib import Path

import watchfiles

POLL_MS = 200  # how often the watcher wakes with nothing to report (stop checks, readiness)


def sources_of(root: Path, sources: Iterable[str]) -> set[Path]:
    """The files to watch: the compiled file and every file its compile read (`diags.sources` keys).

    The root is always watched, even when it could not be read, so fixing it is noticed.
    """
    return {Path(root).resolve(), *(Path(p).resolve() for p in sources)}


class Watcher:
    """Calls `on_change()` on its own thread whenever one of `files` is written, created or removed."""

    def __init__(self, files: Iterable[Path], on_change: Callable[[], Iterable[Path]]):
        self.files: set[Path] = {Path(f).resolve() for f in files}
        self.on_change = on_change
        self.ready = threading.Event()  # set once the operating system is watching
        self.changes = 0  # batches of changes seen, for tests and the status line
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="marionette-watch", daemon=True)

    def start(self) -> Watcher:
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def _wanted(self, _change: watchfiles.Change, path: str) -> bool:
        return Path(path).resolve() in self.files

    def _folders(self) -> list[Path]:
        return sorted({f.parent for f in self.files if f.parent.is_dir()})

    def _run(self) -> None:
        while not self._stop.is_set():
            folders = self._folders()
            if not folders:  # every folder is gone; look again later
                self.ready.set()
                self._stop.wait(POLL_MS / 1000)
                continue
            try:
                self._watch(folders)
            except Exception:  # a folder vanished under the watch, say: start again with what exists
                self._stop.wait(POLL_MS / 1000)

    def _watch(self, folders: list[Path]) -> None:
        for changes in watchfiles.watch(*folders, watch_filter=self._wanted, stop_event=self._stop,
                                        debounce=400, step=50, rust_timeout=POLL_MS, yield_on_timeout=True,
                                        recursive=False, raise_interrupt=False):
            self.ready.set()  # the first (empty) yield comes after the watch is in place
            if not changes:
                continue
            self.changes += 1
            self.files = {Path(f).resolve() for f in self.on_change()}
            if self._folders() != folders:
                return  # watch the new set of folders
