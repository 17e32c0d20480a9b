"""Checks on an output path made before any work, shared by `compile` and `render`."""

from __future__ import annotations

import tempfile
from pathlib import Path

from marionette_lang.compiler.diagnostics import Diagnostics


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
