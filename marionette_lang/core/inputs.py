"""Opening an input file as every reader must (docs/errors.md, E010; issue 13).

A path a user or a source names may be anything: a symbolic link to `/dev/zero`, a FIFO nobody
writes to, a device, a folder, a name with a NUL byte or longer than the system allows, a 20 GB
file. Each reader (sources, takes, recordings, rigs, BVH, C3D, `fmt`) opens through `open_input`,
so each gets the same rule: links are followed, then the target must be a regular file of at most
`limit` bytes. The file is opened with O_NONBLOCK, so even a FIFO swapped in between the check and
the open cannot hang the reader, and checked again on the open descriptor. Every refusal is an
`InputError` whose message is one line saying why, for the caller to locate.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

NAME_MAX = 255  # bytes in one path component, as Linux and macOS allow
PATH_MAX = 4096  # bytes in a whole path


# The sets `recorded_inputs` is filling: every file `open_input` opens meanwhile is added to each
# (a farm's task learns which files its output depends on, marionette_lang/farm/tasks.py).
_RECORDERS: list[set[Path]] = []


@contextlib.contextmanager
def recorded_inputs() -> Iterator[set[Path]]:
    """A set that collects the absolute path of every file opened through `open_input` (and so
    `read_bounded`) while the block runs, links followed."""
    found: set[Path] = set()
    _RECORDERS.append(found)
    try:
        yield found
    finally:
        _RECORDERS.remove(found)


class InputError(OSError):
    """An input that cannot be read; `reason` is the one-line why ("it is a FIFO", ...)."""

    def __init__(self, reason: str, too_large: bool = False) -> None:
        super().__init__(reason)
        self.reason = reason
        self.too_large = too_large  # refused for its size alone: some readers word that their own way

    def __str__(self) -> str:
        return self.reason


def path_problem(path: str | os.PathLike[str]) -> str | None:
    """Why `path` cannot name a file at all (a NUL byte, a part or the whole too long), or None.

    Checked before the path reaches the system, which answers these with ValueError or
    ENAMETOOLONG from wherever the path is first used (resolve, stat, is_file)."""
    text = os.fspath(path)
    if "\x00" in text:
        return "the path holds a NUL byte"
    raw = os.fsencode(text)
    if len(raw) > PATH_MAX:
        return f"the path is {len(raw):,} bytes long, more than the {PATH_MAX} a path may have"
    longest = max((len(part) for part in raw.split(b"/")), default=0)
    if longest > NAME_MAX:
        return f"a part of the path is {longest} bytes long, more than the {NAME_MAX} a file name may have"
    return None


def _kind(mode: int) -> str | None:
    """What a file that is not regular is, in words; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "it is a folder"
    if stat.S_ISFIFO(mode):
        return "it is a FIFO (a named pipe), not a file"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "it is a device, not a file"
    if stat.S_ISSOCK(mode):
        return "it is a socket, not a file"
    return "it is not a regular file"


def _reason(exc: OSError) -> str:
    if exc.errno == errno.ENOENT:
        return "no such file"
    if exc.errno == errno.ELOOP:
        return "its symbolic links loop"
    return exc.strerror or str(exc)


def check_input(path: str | os.PathLike[str], limit: int) -> str | None:
    """Why `path` is not a readable input of at most `limit` bytes, or None; opens nothing."""
    refused = _refusal(path, limit)
    return None if refused is None else refused.reason


def _refusal(path: str | os.PathLike[str], limit: int) -> InputError | None:
    problem = path_problem(path)
    if problem is not None:
        return InputError(problem)
    try:
        info = os.stat(path)  # follows links: the target is what would be read
    except OSError as exc:
        return InputError(_reason(exc))
    return _judge(info, limit)


def _judge(info: os.stat_result, limit: int) -> InputError | None:
    problem = _kind(info.st_mode)
    if problem is not None:
        return InputError(problem)
    if info.st_size > limit:
        return InputError(f"it is {info.st_size:,} bytes, more than the limit of {limit:,}", too_large=True)
    return None


def open_input(path: str | os.PathLike[str], limit: int) -> BinaryIO:
    """The file at `path` opened for binary reading; InputError unless it is a regular file
    (after following links) of at most `limit` bytes. Read it with `read_bounded` or at most
    `limit` bytes: a file may grow after the check."""
    refused = _refusal(path, limit)
    if refused is not None:
        raise refused
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise InputError(_reason(exc)) from None
    try:
        refused = _judge(os.fstat(fd), limit)  # the file opened, which a race may have swapped since the stat
        if refused is not None:
            raise refused
        fcntl.fcntl(fd, fcntl.F_SETFL, fcntl.fcntl(fd, fcntl.F_GETFL) & ~os.O_NONBLOCK)
        for found in _RECORDERS:
            found.add(Path(os.path.realpath(path)))
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path: str | os.PathLike[str], limit: int) -> bytes:
    """The whole file, checked as `open_input` checks it; InputError if it is not, or grows past `limit`."""
    with open_input(path, limit) as handle:
        try:
            data = handle.read(limit + 1)
        except OSError as exc:
            raise InputError(_reason(exc)) from None
    if len(data) > limit:
        raise InputError(f"it grew past the limit of {limit:,} bytes while being read", too_large=True)
    return data


def is_input(path: Path) -> bool:
    """True when `path` names a regular file (links followed), without raising on any path."""
    return path_problem(path) is None and check_input(path, 1 << 62) is None
