"""The project root and what `use` may reach from it (issue 6, docs/modules.md).

The root is the folder of the nearest `marionette.toml` at or above the compiled file, else the
file's own folder. A `use` must stay inside it, so a scene cannot quietly read files from
elsewhere on the machine (a shared checkout, a download): `..` past the root, an absolute path and
a symbolic link resolving outside are errors unless `--allow-outside-root` is given.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

from marionette_lang.compiler.paths import display
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.inputs import InputError, is_input, read_bounded
from marionette_lang.core.names import did_you_mean

CONFIG = "marionette.toml"
MAX_CONFIG_BYTES = 1 << 20
# What marionette.toml may hold: table -> key -> type. Unknown keys are warnings, so a file
# written for a newer marionette still compiles here.
SCHEMA: dict[str, dict[str, type]] = {"project": {"name": str}}
_AT = re.compile(r"\(at line (\d+), column (\d+)\)")


@dataclass(frozen=True)
class Project:
    root: Path  # resolved
    name: str | None = None
    config: Path | None = None


def find_project(entry: Path, diags: Diagnostics) -> Project:
    """The project of `entry` (a resolved file): the nearest marionette.toml's folder, else its own."""
    for folder in (entry.parent, *entry.parent.parents):
        config = folder / CONFIG
        if is_input(config):
            return Project(folder, _read_config(config, diags), config)
    return Project(entry.parent)


def _read_config(path: Path, diags: Diagnostics) -> str | None:
    """The project name from marionette.toml; its errors are E137, unknown keys W137."""
    shown = display(path)
    try:
        text = read_bounded(path, MAX_CONFIG_BYTES).decode("utf-8")
    except InputError as exc:
        diags.error("E137", f"cannot read `{shown}`: {exc.reason}")
        return None
    except UnicodeDecodeError as exc:
        diags.error("E137", f"cannot read `{shown}`: {exc}")
        return None
    diags.sources[shown] = text
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = _AT.search(str(exc))
        line, col = (int(m[1]), int(m[2])) if m else (1, 1)
        diags.error("E137", f"`{shown}` is not valid TOML: {_AT.sub('', str(exc)).strip()}",
                    Span(shown, line, col, line, col + 1), "an empty file, or `[project]` with `name = \"...\"`")
        return None
    name: str | None = None
    for table, value in data.items():
        if table not in SCHEMA or not isinstance(value, dict):
            diags.warning("W137", f"`{shown}`: unknown entry `{table}` (ignored)", _line_of(shown, text, table),
                          did_you_mean(table, SCHEMA) or "marionette.toml knows: [project]")
            continue
        for key, item in value.items():
            kind = SCHEMA[table].get(key)
            if kind is None:
                diags.warning("W137", f"`{shown}`: unknown key `{table}.{key}` (ignored)", _line_of(shown, text, key),
                              did_you_mean(key, SCHEMA[table]) or f"[{table}] knows: " + ", ".join(SCHEMA[table]))
            elif not isinstance(item, kind):
                diags.error("E137", f"`{shown}`: `{table}.{key}` must be a string", _line_of(shown, text, key))
            else:
                name = item
    return name


def _line_of(shown: str, text: str, word: str) -> Span | None:
    """The first line that starts with `word` (a key or `[table]`), for a located message."""
    for i, line in enumerate(text.split("\n"), 1):
        stripped = line.lstrip().lstrip("[").lstrip()
        if stripped.startswith(word):
            col = len(line) - len(stripped) + 1
            return Span(shown, i, col, i, col + len(word))
    return None


@dataclass(frozen=True)
class Escape:
    code: str  # E130 `..`, E131 absolute, E132 symbolic link
    what: str  # how the path leaves the root, the message's tail


def escape(rel: str, including: Path, root: Path) -> Escape | None:
    """How `use "rel"` in `including` (a resolved file) leaves `root`, or None when it stays inside."""
    if Path(rel).is_absolute():
        return Escape("E131", f"is an absolute path (the project root is `{root}`)")
    if not Path(os.path.normpath(including.parent / rel)).is_relative_to(root):
        return Escape("E130", f"climbs out of the project root `{root}` with `..`")
    real = (including.parent / rel).resolve()  # what the loader opens: links first, then `..`
    if real.is_relative_to(root):
        return None
    step, link = including.parent, None
    for part in Path(rel).parts:
        step = step / part
        if step.is_symlink():
            link = step
            break
    shown = f"`{os.path.relpath(link, including.parent)}`" if link is not None else "a symbolic link"
    return Escape("E132", f"goes through the symbolic link {shown} to `{real}`, outside the project root `{root}`")
