"""Diagnostics as the text a task sends back: what the single command would print."""

from __future__ import annotations

from marionette_lang.core.diagnostics import Diagnostics, render

SHOWN = 240  # as core.diagnostics prints to a terminal


def diagnostics_text(diags: Diagnostics) -> str:
    return "\n".join(render(d, diags.sources, shown=SHOWN) for d in diags.items)


def warnings_of(diags: Diagnostics) -> tuple[str, ...]:
    return tuple(render(d, diags.sources, shown=SHOWN) for d in diags.items if d.severity != "error")
