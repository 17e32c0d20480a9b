"""Output paths: checks made before any work, and writes that leave a whole file or none.

Shared by `compile`, `render`, `import`, `export` and take writers."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from marionette_lang.core.diagnostics import Diagnostics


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


def usual_mode(path: Path | str) -> None:
    """The mode a plain `open()` would give: mkstemp makes files private to their owner."""
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, 0o666 & ~mask)


def write_atomic(path: Path, write: Callable[[BinaryIO], None]) -> None:
    """`write` into a temporary file in the target's folder, then rename it into place, so a failed
    run leaves the old file (or none), never half a new one."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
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
