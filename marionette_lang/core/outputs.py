"""Output paths: checks made before any work, and writes that leave a whole file or none.

Shared by `compile`, `render`, `import`, `export`, `solve`, `simulate --truth`, `calibrate`, `new`
and the take writers (docs/cli.md, "Outputs").

Every temporary file of an output `DIR/NAME` is `DIR/.NAME.PID.X.tmp[.EXT]`, PID being its
writer's process id: a run that is killed outright (SIGKILL, power loss) cannot remove its own,
so `check_targets` removes those of the outputs it is about to write whose writer is no longer
running. A live writer's file is never touched, whatever its age.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import BinaryIO

from marionette_lang.core.diagnostics import Diagnostics

# A temporary file's name after `.NAME.`: the writer's pid, one more part (mkstemp's random
# letters, or the USD writer's counter), `.tmp`, then maybe an extension (or pxr's random letters).
# Read both ways, so a NAME holding dots and digits is still found.
_TEMP_GREEDY = re.compile(r"\.(?P<name>.+)\.(?P<pid>[0-9]+)\.[^.]+\.tmp(?:\.[^.]+)?")
_TEMP_LAZY = re.compile(r"\.(?P<name>.+?)\.(?P<pid>[0-9]+)\.[^.]+\.tmp(?:\.[^.]+)?")


def writable_folder(path: Path, shown: str, diags: Diagnostics) -> bool:
    """Whether `path`'s folder exists and takes a new file (probed by creating and removing one)."""
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        what = "is a file, not a folder" if folder.exists() else "does not exist"
        diags.error("E061", f"cannot write `{shown}`: `{folder}` {what}", None, "create the folder first")
        return False
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".marionette-probe-"):
            pass
    except OSError as exc:
        diags.error("E061", f"cannot write `{shown}`: folder `{folder}` is not writable ({exc.strerror or exc})",
                    None, "pick a folder you can write to")
        return False
    return True


def free_bytes(path: Path) -> int | None:
    """The free space of the disk `path` would be written to (None where the system cannot say)."""
    folder = path.parent if str(path.parent) else Path(".")
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def _stat(path: Path) -> os.stat_result | None:
    """`path`'s status, symlinks followed; None when it does not exist or cannot be named (a NUL)."""
    try:
        return os.stat(path)
    except (OSError, ValueError):
        return None


def read_only(path: Path, status: os.stat_result | None = None) -> bool:
    """Whether an existing `path` is one its owner marked not to be written: no write permission
    for this user, or (since the superuser may write anything) no write bit at all."""
    status = status or _stat(path)
    if status is None:
        return False
    return not status.st_mode & 0o222 or not os.access(path, os.W_OK)


def check_targets(targets: Iterable[Path], sources: Iterable[Path], force: bool, diags: Diagnostics) -> bool:
    """Whether every target may be written, before any work; errors go to `diags`.

    A target that is one of `sources` (the same file, by device and inode: a symlink or a hard
    link to the input counts) is refused with E069, `--force` or not: `compile self.usda` must not
    replace its own source. An existing target that is read-only (a file, or the empty folder
    `new` would fill) is refused with E061 unless `force`: renaming over it needs no write
    permission on it, so without this check it would be silently replaced. When all may be
    written, the stale temporary files of their earlier, killed writers are removed
    (`remove_stale_temporaries`)."""
    inputs: dict[tuple[int, int], Path] = {}
    for source in sources:
        status = _stat(source)
        if status is not None:
            inputs.setdefault((status.st_dev, status.st_ino), source)
    wanted = list(targets)
    ok = True
    for target in wanted:
        status = _stat(target)
        if status is None:
            continue
        source = inputs.get((status.st_dev, status.st_ino))
        if source is not None:
            what = ("it is the input file itself" if os.path.abspath(source) == os.path.abspath(target)
                    else f"it is the input `{source}` under another name (a link)")
            diags.error("E069", f"cannot write `{target}`: {what}, which writing would replace", None,
                        "name another output with -o (--force does not allow this)")
            ok = False
        elif not force and read_only(target, status):
            diags.error("E061", f"cannot write `{target}`: it exists and is read-only", None,
                        "pass --force to replace it, or make it writable first (chmod u+w)")
            ok = False
    if ok:
        remove_stale_temporaries(wanted)
    return ok


def check_target(path: Path, sources: Iterable[Path], force: bool, diags: Diagnostics) -> bool:
    """`check_targets` for one output."""
    return check_targets([path], sources, force, diags)


def temp_prefix(path: Path) -> str:
    """The start of a temporary file's name for `path`, `.NAME.PID.`: what `remove_stale_temporaries`
    reads its writer from."""
    return f".{path.name}.{os.getpid()}."


def _running(pid: int) -> bool:
    """Whether process `pid` exists here (ours, or anyone's: signal 0 only asks). In doubt, yes."""
    if pid <= 0 or pid == os.getpid():
        return True  # 0 and negatives name process groups, not a writer; our own files are ours to finish
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (OSError, OverflowError):
        return True  # PermissionError: another user's live process
    return True


def stale_temporaries(targets: Iterable[Path], directories: bool = False) -> list[Path]:
    """The temporary files beside `targets` left by writers that are no longer running: one
    listing per folder, however many targets it holds (a render's thousands of frames). With
    `directories`, the temporary folders instead (a report is built in one, report.folder)."""
    folders: dict[Path, set[str]] = {}
    for target in targets:
        folders.setdefault(target.parent if str(target.parent) else Path("."), set()).add(target.name)
    found: list[Path] = []
    for folder, names in folders.items():
        try:
            with os.scandir(folder) as entries:
                listed = [(e.name, e) for e in entries if e.name.startswith(".") and ".tmp" in e.name]
        except OSError:
            continue
        for name, entry in listed:
            pids = {int(m["pid"]) for m in (_TEMP_GREEDY.fullmatch(name), _TEMP_LAZY.fullmatch(name))
                    if m is not None and m["name"] in names}
            try:
                regular = entry.is_dir(follow_symlinks=False) if directories else entry.is_file(follow_symlinks=False)
            except OSError:
                continue
            if regular and pids and not any(_running(pid) for pid in pids):
                found.append(folder / name)
    return found


def remove_stale_temporaries(targets: Iterable[Path]) -> list[Path]:
    """Remove `stale_temporaries(targets)`; the files removed (one another run removed first is not)."""
    removed: list[Path] = []
    for path in stale_temporaries(targets):
        try:
            path.unlink()
        except OSError:
            continue
        removed.append(path)
    return removed


def usual_mode(path: Path | str) -> None:
    """The mode a plain `open()` would give: mkstemp makes files private to their owner."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def write_atomic(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """`write` into a temporary file in the target's folder, then rename it into place, so a failed
    or interrupted run (Ctrl-C, SIGTERM) leaves the old file (or none), never half a new one."""
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path), suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        usual_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    write_atomic(path, lambda handle: handle.write(text.encode("utf-8")))


def folders_to_create(path: Path, shown: str, diags: Diagnostics) -> tuple[Path, ...] | None:
    """The folders missing before `path` can be written, outermost first (empty when its folder
    exists and takes a new file); None, with E061 in `diags` saying why, when they cannot be made:
    a part of the way is a file, or the deepest existing folder takes no new folder (probed by
    making and removing one). Nothing is created here: `create_folders` does that, after every check."""
    folder = path.parent if str(path.parent) else Path(".")
    missing: list[Path] = []
    existing = folder
    while not os.path.lexists(existing) and existing != existing.parent:
        missing.append(existing)
        existing = existing.parent
    if not missing:
        return () if writable_folder(path, shown, diags) else None
    if not existing.is_dir():
        diags.error("E061", f"cannot write `{shown}`: `{existing}` is a file, not a folder, so `{folder}` "
                    "cannot be created", None, "remove the file or pick another folder")
        return None
    try:
        os.rmdir(tempfile.mkdtemp(dir=existing, prefix=".marionette-probe-"))
    except OSError as exc:
        diags.error("E061", f"cannot write `{shown}`: `{folder}` does not exist and cannot be created, since "
                    f"`{existing}` is not writable ({exc.strerror or exc})", None,
                    "create the folder first, or pick a folder you can write to")
        return None
    return tuple(reversed(missing))


def create_folders(folders: Iterable[Path], shown: str, report: Callable[[str], None]) -> str | None:
    """Make `folders` (outermost first, from `folders_to_create`), telling `report` of each one made;
    None, or why one could not be made, the ones made so far removed again (nothing half-made stays)."""
    made: list[Path] = []
    for folder in folders:
        try:
            folder.mkdir()
        except FileExistsError:
            if folder.is_dir():
                continue  # made meanwhile by another writer: fine
            reason = f"`{folder}` is a file, not a folder"
        except OSError as exc:
            reason = f"`{folder}` cannot be created ({exc.strerror or exc})"
        else:
            made.append(folder)
            continue
        for done in reversed(made):
            with contextlib.suppress(OSError):
                done.rmdir()
        return f"cannot write `{shown}`: {reason}"
    for folder in made:
        report(f"created folder `{folder}`")
    return None
