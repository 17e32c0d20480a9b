"""Hover text (Markdown): a segment's dimensions and limits, what a declared name is."""

from __future__ import annotations

import math

from lark import Tree

from marionette_lang.compiler.declarations import Decl
from marionette_lang.compiler.source import STD_DIR, display
from marionette_lang.compiler.syntax import child, subtrees, tokens
from marionette_lang.core.ir import AXES, Segment
from marionette_lang.lsp.layers import layer_hover
from marionette_lang.lsp.positions import shown_file
from marionette_lang.lsp.symbols import Index, Ref, is_rest


def cm(metres: float) -> str:
    return f"{metres * 100:.6g}cm"


def deg(radians: float) -> str:
    return f"{math.degrees(radians):.6g}deg"


def place(shown: str) -> str:
    """A file as users name it: `std.human` for the library, else its path."""
    file = shown_file(shown)
    return f"std.{file.stem}" if file.parent == STD_DIR else shown


def hover(index: Index, ref: Ref) -> str | None:
    if ref.kind == "segment":
        return _segment(index, ref)
    if ref.kind == "file":
        return f"**file** `{place(display(ref.file))}`" if ref.file is not None else None
    if is_rest(ref):
        return "**pose** `rest`: the built-in rest pose (every segment at its `rest` angles)"
    layer = layer_hover(index, ref)  # a figure's source: how it lies over what is below
    if ref.kind == "layer":
        return layer
    decl = index.decl(ref.kind, ref.name)
    if decl is None:
        return layer
    head = _head_line(index, decl)
    about = _about(index, decl)
    where = f"{place(decl.span.path)}, line {decl.span.line}"
    return "\n\n".join(p for p in (f"```marionette\n{head}\n```" if head else "", about, layer, where) if p)


def _segment(index: Index, ref: Ref) -> str | None:
    body, seg = index.body(ref.owner), index.segment(ref)
    if body is None or seg is None:
        return None
    owner = f"species `{body.name}` (class `{body.class_name}`)" if body.kind == "species" else f"class `{body.name}`"
    parent = f" · parent `{body.segments[seg.parent].name}`" if seg.parent >= 0 else ""
    parts = [f"**segment** `{seg.name}` of {owner}",
             f"length {cm(seg.length)} · radius {cm(seg.radius)}{parent}",
             "limit " + " · ".join(_limit(seg, i) for i in range(len(AXES)))]
    rest = [f"{AXES[i]} {deg(a)}" for i, a in enumerate(seg.rest) if a]
    if rest:
        parts.append("rest " + " · ".join(rest))
    if seg.lock is not None:
        lock = seg.lock
        parts.append(f"lock {AXES[lock.axis]} unless {AXES[lock.cond_axis]} > {deg(lock.threshold)}")
    return "\n\n".join(parts)


def _limit(seg: Segment, axis: int) -> str:
    bounds = seg.limits[axis] if axis < len(seg.limits) else None
    return f"{AXES[axis]} free" if bounds is None else f"{AXES[axis]} {deg(bounds[0])}..{deg(bounds[1])}"


def _head_line(index: Index, decl: Decl) -> str:
    text = index.text(decl.span.path)
    lines = text.split("\n") if text is not None else []
    return lines[decl.span.line - 1].strip() if 0 < decl.span.line <= len(lines) else ""


def _about(index: Index, decl: Decl) -> str:
    tree, kind = decl.tree, decl.kind
    if kind in ("class", "species"):
        body = index.body(decl.name)
        if body is None:
            return f"**{kind}** `{decl.name}`"
        extends = f" · extends `{body.lineage[1]}`" if kind == "class" and len(body.lineage) > 1 else ""
        of = f" of class `{body.class_name}`" if kind == "species" else ""
        stature = f" · stature {cm(body.stature)}" if body.stature is not None else ""
        return f"**{kind}** `{decl.name}`{of}{extends} · {len(body.segments)} segments{stature}"
    target = index.pose_target(decl.name) if kind == "pose" else _target(tree)
    about = f"**{kind}** `{decl.name}`" + (f" for `{target}`" if target else "")
    counts = {"pose": ("pose_item", "segment line"), "script": ("key", "key"), "tracker": ("led", "LED group"),
              "scene": ("figure", "figure")}
    if kind in counts:
        data, noun = counts[kind]
        n = sum(1 for t in subtrees(tree) if t.data == data)
        about += f" · {n} {noun}{'s' * (n != 1)}"
    ids = child(tree, "ids") if kind == "tracker" else None
    if ids is not None:  # issue 16: the garment's block on a stream shared with other performers
        low, high = tokens(ids)
        about += f" · LED ids {low}..{high}"
    base = child(tree, "base")
    if kind == "pose" and base is not None:
        about += f" · extends `{tokens(base)[0]}`"
    return about


def _target(tree: Tree) -> str | None:
    target = child(tree, "target")
    return str(tokens(target)[0]) if target is not None else None
