"""What a task is: a named piece of work that writes one output file, with what its output
depends on (the options and the package version as text, and the files it reads).

A task's job is a picklable callable (a frozen dataclass at module level of `farm.jobs`): it
travels to a worker by value, and the worker reads the input files from the same paths the
client named (docs/farm.md, "What travels to a worker").
"""

from __future__ import annotations

import hashlib
import os
import socket
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Protocol

from marionette_lang import __version__

CHUNK = 1 << 20


class TaskFailed(Exception):
    """The task's inputs have errors: the message is its diagnostics, as the single command prints them."""


@dataclass(frozen=True)
class Outcome:
    """What a job reports: lines to show (warnings, the `wrote` line) and input files it read
    that the recorder could not see (those read by an earlier task of the same worker, cached)."""

    notes: tuple[str, ...] = ()
    inputs: frozenset[Path] = frozenset()


class Job(Protocol):
    def __call__(self, staged: Path) -> Outcome:
        """Write the output to `staged` (the output's own name, in a private folder); raise
        TaskFailed with the diagnostics when the inputs have errors."""
        ...


@dataclass(frozen=True)
class Task:
    name: str  # how the task is shown: "frame 57", "walk1.mtake"
    output: Path  # the one file it commits (absolute)
    job: Job
    settings: str  # the options and the task's identity, as canonical text
    inputs: tuple[Path, ...] = ()  # the files the client knows it reads; more are found as it runs

    @property
    def fingerprint(self) -> str:
        """The hash of everything but the input files' contents: settings and package version."""
        return hashlib.sha256(f"marionette_lang {__version__}\n{self.settings}".encode()).hexdigest()


Status = Literal["done", "committed", "failed"]


@dataclass(frozen=True)
class Result:
    """One task's end: `done` (written and committed now), `committed` (a retry found the output
    already committed for the same inputs: nothing written) or `failed` (`error` says why)."""

    name: str
    output: Path
    status: Status
    worker: str
    inputs: dict[str, str] = field(default_factory=dict)  # every file it read -> sha256
    stamp: tuple[int, int, int] | None = None  # the committed output's inode, size and mtime_ns
    notes: tuple[str, ...] = ()
    error: str | None = None


def worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def digest(path: Path) -> str | None:
    """The sha256 of a file's bytes; None when it cannot be read (gone: the task is stale)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            while chunk := handle.read(CHUNK):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


class Digests:
    """Each file hashed once a run, however many tasks read it (a render's frames share theirs)."""

    def __init__(self) -> None:
        self._known: dict[str, str | None] = {}

    def of(self, path: str | Path) -> str | None:
        key = str(path)
        if key not in self._known:
            self._known[key] = digest(Path(key))
        return self._known[key]

    def all(self, paths: Iterable[str | Path]) -> dict[str, str]:
        found = {str(p): self.of(p) for p in paths}
        return {p: d for p, d in sorted(found.items()) if d is not None}

    def unchanged(self, recorded: dict[str, str]) -> bool:
        return all(self.of(path) == value for path, value in recorded.items())


def stamp(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime_ns): an output is the one committed while these match."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns
