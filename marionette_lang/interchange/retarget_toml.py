"""`--map MAP.toml`: a name map written by hand, read with its lines kept so every problem is located.

```toml
base = "cmu"                              # optional: start from a built-in map
root = "Hips"                             # optional: the joint that carries the root (default the ROOT)
[bones]
left_thigh = "LeftUpLeg"                  # from that joint to its only child joint (or End Site)
left_foot = ["LeftFoot", "LeftToe.end"]   # from one joint to another; NAME.end is NAME's End Site
```

tomllib gives values without positions, so a key's place is found again in the text: each
`[bones]` key is looked up on the lines of that table, and a message points at the value. A file
that is not TOML is reported where tomllib says (E111, as every map problem is).
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.names import did_you_mean
from marionette_lang.interchange.retarget_maps import BUILT_IN, Bone, BoneMap

KEYS = ("base", "root", "bones")


class MapError(ValueError):
    """A map file that cannot be used; already reported."""


def read_map(path: Path, diags: Diagnostics) -> BoneMap:
    """The map in `path` (raises MapError after reporting E111)."""
    where = str(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        diags.error("E111", f"cannot read the map `{path}`: {getattr(exc, 'strerror', None) or exc}", None,
                    "give a UTF-8 TOML file (docs/interchange.md, Retargeting)")
        raise MapError from None
    diags.sources[where] = text
    lines = text.splitlines()

    def fail(message: str, line: int, col: int, width: int, hint: str | None = None) -> MapError:
        diags.error("E111", message, Span(where, line, col, line, col + max(width, 1)), hint)
        return MapError()

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        found = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        line, col = (int(found[1]), int(found[2])) if found else (1, 1)
        raise fail(f"the map is not TOML: {str(exc).split(' (at ')[0]}", line, col, 1,
                   "see docs/interchange.md, Retargeting, for the format") from None
    for key in data:
        if key not in KEYS:
            line, col = _find(lines, None, key)
            raise fail(f"unknown key `{key}` in a map", line, col, len(key),
                       did_you_mean(key, KEYS) or "a map has `base`, `root` and a `[bones]` table")
    base = data.get("base")
    if base is not None and base not in BUILT_IN:
        line, col = _find(lines, None, "base", str(base))
        raise fail(f"`{base}` is not a built-in map", line, col, len(str(base)) + 2,
                   did_you_mean(str(base), BUILT_IN) or "built-in maps: " + ", ".join(BUILT_IN))
    root = data.get("root")
    if root is not None and not isinstance(root, str):
        line, col = _find(lines, None, "root")
        raise fail("`root` must be a joint's name in quotes", line, col, 4)
    table = data.get("bones", {})
    if not isinstance(table, dict):
        line, col = _find(lines, None, "bones")
        raise fail("`bones` must be a table: `[bones]` then `segment = \"Joint\"` lines", line, col, 5)
    bones = {b.segment: b for b in (BUILT_IN[base].bones if base else ())}
    for segment, value in table.items():
        line, col = _find(lines, "bones", segment)
        names = [value] if isinstance(value, str) else value
        if not (isinstance(names, list) and 1 <= len(names) <= 2 and all(isinstance(n, str) and n for n in names)):
            raise fail(f"`{segment}` must name a joint, or two in a list (from, to)", line, col, len(segment),
                       f'{segment} = "Joint" or {segment} = ["FromJoint", "ToJoint"]')
        span = Span(where, line, col, line, col + len(segment))
        bones[segment] = Bone(segment, (names[0],), (names[1],) if len(names) == 2 else (), span)
    root_span = None
    if root is not None:
        line, col = _find(lines, None, "root", root)
        root_span = Span(where, line, col, line, col + len(root) + 2)
    base_map = BUILT_IN[base] if base else None
    return BoneMap(path.stem, (root,) if root else (base_map.root if base_map else ()), tuple(bones.values()),
                   where, root_span)


def value_span(span: Span, text: str, name: str) -> Span:
    """Where `name` is quoted on a map line (the key's span when it is not found there)."""
    lines = text.splitlines()
    if 1 <= span.line <= len(lines):
        at = lines[span.line - 1].find(f'"{name}"')
        if at < 0:
            at = lines[span.line - 1].find(f"'{name}'")
        if at >= 0:
            return Span(span.path, span.line, at + 1, span.line, at + len(name) + 3)
    return span


def _find(lines: list[str], table: str | None, key: str, value: str | None = None) -> tuple[int, int]:
    """The line and column (1-based) of `key = ...` in `[table]` (None: before any table), else 1, 1."""
    current: str | None = None
    pattern = re.compile(r'^\s*(?:"(?P<q>[^"]*)"|\'(?P<s>[^\']*)\'|(?P<b>[A-Za-z0-9_-]+))\s*=')
    for n, line in enumerate(lines, start=1):
        header = re.match(r"^\s*\[\s*([^\]]+?)\s*\]", line)
        if header:
            current = header[1].strip().strip('"')
            continue
        found = pattern.match(line)
        if found and current == table and key in (found["q"], found["s"], found["b"]):
            if value is not None and (at := line.find(f'"{value}"')) >= 0:
                return n, at + 1
            return n, found.start("q" if found["q"] is not None else "s" if found["s"] is not None else "b") + 1
    return 1, 1
