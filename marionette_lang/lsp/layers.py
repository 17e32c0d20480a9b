"""Hover text for a figure's motion source as a layer (issue 16): what it drives and how it mixes.

Read from the syntax and the compile's bodies and poses, as other hovers are: the segments a
`play` drives are those its script's key poses and tracks name (docs/motion.md, "Layers").
"""

from __future__ import annotations

from lark import Tree

from marionette_lang.compiler.syntax import child, subtrees, tokens
from marionette_lang.lsp.symbols import Index, Ref

SHOWN = 8  # segment names listed before "and N more"


def layer_hover(index: Index, ref: Ref) -> str | None:
    """`**layer** · drives `lower`, `hand` · add · weight 0.5 · blend 10 frames`, or None off a source."""
    source = ref.source
    if source is None:
        return None
    parts = ["**layer** " + _drives(index, ref, source)]
    options = {t.data: t for t in subtrees(source)}
    if "layer_add" in options:
        parts.append("`add`: its rotations are added to what is below (R = R_below R_rest^-1 R_source)")
    else:
        parts.append("replaces what is below on those segments")
    weight = options.get("layer_weight")
    if weight is not None:
        parts.append(f"weight {weight.children[0]}")
    blend = options.get("layer_blend")
    if blend is not None:
        parts.append(f"blend {blend.children[0]} frames from its start")
    return " · ".join(parts)


def _drives(index: Index, ref: Ref, source: Tree) -> str:
    if source.data == "walk":
        return "drives the segments the walker places (all but the hands and feet) and the root"
    if source.data == "take":
        via = child(source, "via")
        return ("drives the segments its tracker binds and the root" if via is not None
                else "drives the segments the take carries")
    body = index.body(ref.owner)
    decl = index.decl("script", ref.name)
    if body is None or decl is None:
        return "drives the segments its script names"
    named: set[int] = set()
    for item in subtrees(decl.tree):
        if item.data == "key":
            pose = str(item.children[0])
            named |= index.poses.named(pose, body) if pose in index.table.pose else set()
        elif item.data == "track":
            name = str(tokens(item)[0])
            named |= {body.index(name)} if name in body.names else set()
    names = [f"`{body.segments[i].name}`" for i in sorted(named)]
    if not names:
        return "drives no segment (its keys are `rest`)"
    more = f" and {len(names) - SHOWN} more" if len(names) > SHOWN else ""
    return f"drives {', '.join(names[:SHOWN])}{more}"

