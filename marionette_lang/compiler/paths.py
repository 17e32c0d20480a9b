"""How messages name files, and where the standard library lives.

They live apart from compiler.source, the loader, because compiler.project names files in its messages
too and source calls project: both import them from here, and project never imports source.
"""

from __future__ import annotations

import os
from pathlib import Path

from marionette_lang.core.diagnostics import Span

STD_DIR = Path(__file__).resolve().parent.parent / "std"


def display(path: Path) -> str:
    """A path as users typed it: relative to the working directory when inside it."""
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return str(path)
    return str(path) if rel.startswith("..") else rel


def named(path: Path | str) -> str:
    """A file as messages name it: `std.human` for a file of the standard library (its install path
    says nothing to the user), else as `display` shows it. A str is a path as `display` gave it."""
    file = Path(os.path.abspath(path))
    if file.parent == STD_DIR and file.suffix == ".mar":
        return f"std.{file.stem}"
    return display(path) if isinstance(path, Path) else path


def location(where: Span) -> str:
    """`path:line` of a span for a message, with the standard library named as `named` does."""
    return f"{named(where.path)}:{where.line}"
