"""Settings written twice: an error, not a silent "last one wins".

`fps 30` then `fps 24`, `length` twice on a segment, `left_arm x` twice in a pose: a
reader of the file cannot tell which was meant, so the second is reported, pointing at
the first. Lists (segments, keys, plays, figures) are not settings and may repeat.
"""

from __future__ import annotations

from collections.abc import Iterator

from lark import Token, Tree

from marionette_lang.compiler.syntax import span
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.grammar import ParsedFile

SETTINGS = {
    "class_decl": {"stature", "scale", "default_radius"},
    "species_decl": {"stature", "scale", "default_radius"},
    "script_decl": {"fps"},
    "scene_decl": {"fps", "frames"},
    "tracker_decl": {"calibration", "rate", "lowpass", "ids"},
}
ATTRS = {"parent", "length", "radius", "rest_at", "lock"}


def _keys(node: Tree) -> Iterator[tuple[str, Tree]]:
    """(setting, node) pairs of the settings `node` holds directly."""
    kind = node.data
    if kind in SETTINGS:
        for child in node.children:
            if isinstance(child, Tree) and child.data in SETTINGS[kind]:
                yield child.data.replace("_", " "), child
    elif kind in ("segment", "root_decl"):
        for attr in node.children:
            if not isinstance(attr, Tree):
                continue
            if attr.data in ATTRS:
                yield attr.data.replace("_", " "), attr
            elif attr.data in ("rest", "limit"):
                for part in attr.children:
                    yield f"{attr.data} {part.children[0]}", part
    elif kind == "pose_decl":
        for item in node.children:
            if isinstance(item, Tree) and item.data == "pose_item":
                segment = str(item.children[0])
                for part in item.children[1:]:
                    axis = "at" if part.data == "at" else str(part.children[0])
                    yield f"{segment} {axis}", part
    elif kind == "figure":
        for child in node.children:
            if isinstance(child, Tree) and child.data in ("at", "facing"):
                yield child.data, child


def _plain_segment(node: Tree) -> bool:
    """A segment or root line that sets each attribute once and has no per-axis list: most lines
    of a large class, told with one set of its attributes' kinds instead of `_keys`'s pass."""
    children = node.children
    attrs = children[1:] if node.data == "segment" else children  # a segment's first child is its name
    kinds = {c.data for c in attrs if isinstance(c, Tree)}
    return len(kinds) == len(attrs) and "rest" not in kinds and "limit" not in kinds


def check_repeats(parsed: ParsedFile, diags: Diagnostics) -> None:
    stack = [c for c in parsed.tree.children if isinstance(c, Tree)]
    while stack:
        node = stack.pop()
        if node.data in ("segment", "root_decl") and _plain_segment(node):
            continue
        seen: dict[str, Tree] = {}
        for key, where in _keys(node):
            if key in seen:
                first = span(parsed.path, seen[key])
                name = next((str(c) for c in node.children if isinstance(c, Token)), node.data)
                diags.error("E031", f"`{key}` is set twice in `{name}` (first on line {first.line})",
                            span(parsed.path, where), "keep one: the file should say what it means once")
            else:
                seen[key] = where
        if node.data in ("scene_decl", "class_decl", "species_decl"):
            stack.extend(c for c in node.children if isinstance(c, Tree) and c.data in ("figure", "segment",
                                                                                          "root_decl"))
