"""`walk { torso 55cm step 70cm speed 1.3m/s steps 6 timing even }`: options to a solved walk.

Options are free-form `name value` pairs (like style options), so an unknown one is a
located error with a did-you-mean rather than a syntax error. The walker's points are
mapped onto the figure's body (runtime.walk_map) and solved to angles (runtime.solve).
"""

from __future__ import annotations

import numpy as np
from lark import Token, Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.samples import SampleChecks
from marionette_lang.compiler.syntax import span, subtrees
from marionette_lang.core.diagnostics import Span
from marionette_lang.core.ir import Body, Layer, Samples
from marionette_lang.core.names import did_you_mean
from marionette_lang.runtime.walk import TIMINGS

OPTIONS = {
    "torso": units.LENGTH, "hip_excursion": units.LENGTH, "shoulder_excursion": units.LENGTH,
    "step": units.LENGTH, "speed": units.SPEED, "steps": units.COUNT, "frames": units.COUNT, "timing": "word",
}
MAX_WALK_FRAMES = 1_000_000


def read_walk(src: SampleChecks, path: str, part: Tree, figure: str, body: Body, fps: float,
              solved: dict[object, object]) -> Samples | None:
    """A `walk { ... }` block to samples; `solved` keeps each distinct walk's solution for the compile."""
    from marionette_lang.runtime.solve import Solution, solve
    from marionette_lang.runtime.walk import WalkParams, walk_frame_count, walk_points
    from marionette_lang.runtime.walk_map import figure_torso, missing_segments, walk_targets

    diags = src.diags
    where = span(path, part)
    head = keyword_span(path, part)
    values: dict[str, float | str] = {}
    seen: dict[str, int] = {}
    ok = True
    for opt in (t for t in subtrees(part) if t.data == "walk_opt"):
        name_tok, value_tok = opt.children
        assert isinstance(name_tok, Token) and isinstance(value_tok, Token)
        name = str(name_tok)
        if name not in OPTIONS:
            diags.error("E093", f"unknown walk option `{name}`", span(path, name_tok),
                        did_you_mean(name, OPTIONS) or "options: " + ", ".join(OPTIONS))
            ok = False
            continue
        if name in seen:
            diags.error("E031", f"`{name}` is set twice in the walk of `{figure}` (first on line {seen[name]})",
                        span(path, opt), "keep one: the file should say what it means once")
            ok = False
            continue
        seen[name] = name_tok.line or 1
        kind = OPTIONS[name]
        if kind == "word":
            if value_tok.type != "NAME" or str(value_tok) not in TIMINGS:
                diags.error("E093", f"`timing {value_tok}`: timing is `angular` or `even`", span(path, value_tok),
                            did_you_mean(str(value_tok), TIMINGS) or "angular: even angles of the limbs (the "
                            "thesis's); even: even intervals of time")
                ok = False
            else:
                values[name] = str(value_tok)
            continue
        if value_tok.type != "NUMBER":
            diags.error("E020", f"`{name}` needs a number, not `{value_tok}`", span(path, value_tok),
                        f"for example `{name} {units.EXAMPLES.get(kind, '6')}`")
            ok = False
            continue
        value = units.token_quantity(path, value_tok, kind, diags)
        if value is None:
            ok = False
        else:
            values[name] = value
    missing = missing_segments(body)
    if missing:
        names = ", ".join(missing[:4]) + (f" and {len(missing) - 4} more" if len(missing) > 4 else "")
        diags.error("E094", f"a walk needs segment{'s' if len(missing) > 1 else ''} {names}, which "
                    f"{body.name} does not have", head, "walks drive std.human and classes extending it")
        ok = False
    if values.get("timing") == "even" and "frames" in values:
        diags.error("E095", "`frames` sets the length of an angular walk; an even walk lasts steps x step / speed",
                    head, "drop `frames`, or write `timing angular`")
        ok = False
    start = src.start_frame(path, part)
    if not ok or start is None:
        return None
    try:  # the default torso is the figure's own (missing_segments passed: the names exist)
        given = {k: (int(v) if OPTIONS[k] == units.COUNT else v) for k, v in values.items()}
        params = WalkParams(**{"torso": figure_torso(body), **given})
        count = walk_frame_count(params, fps)
        if count > MAX_WALK_FRAMES:
            raise ValueError(f"the walk would last {count:,} frames, more than {MAX_WALK_FRAMES:,}")
        key = (params, float(fps), id(body))
        if key not in solved:
            targets = walk_targets(body, walk_points(params, fps))
            seen = ~np.isnan(targets).all(axis=(0, 2))  # the segments the walker places a point for
            seen[0] = True  # and the root, which carries the walk
            solved[key] = (solve(body, targets), tuple(int(i) for i in np.flatnonzero(seen)))
    except ValueError as exc:
        diags.error("E095", f"walk of `{figure}`: {exc}", head, "see docs/walk.md for each option's range")
        return None
    solution, drives = solved[key]  # type: ignore[misc]
    assert isinstance(solution, Solution)
    src.length_warnings(solution.warnings, f"walk of `{figure}`", head)
    angles = src.within_limits(solution.angles, body, f"walk of `{figure}`", head, start)
    if angles is None:
        return None
    return Samples("walk", "walk", start, 1.0, angles, solution.root_at, where, Layer(drives))


def keyword_span(path: str, part: Tree) -> Span:
    """The `walk` keyword's span: a caret under the whole block would cover several lines."""
    full = span(path, part)
    return Span(path, full.line, full.col, full.line, full.col + 4)
