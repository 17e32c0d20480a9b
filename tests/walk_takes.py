"""The walker's 13 points as a point take, for the tests that need a take file of a walk.

Nothing in the package writes a walk as a take, so this lives beside the tests rather than in
runtime.walk, which then needs no take format. pytest puts this folder on the import path
(`from walk_takes import walk_take`); bench, run from the repository root, would import
`tests.walk_takes`.
"""

from __future__ import annotations

from marionette_lang.core.take import Take
from marionette_lang.runtime.walk import WALK_POINTS, WalkParams, walk_points


def walk_take(params: WalkParams, fps: float) -> Take:
    """The 13 points as a point take (untyped, like markers), with the walk's options as metadata."""
    meta = {name: str(getattr(params, name)) for name in WalkParams.__dataclass_fields__}
    return Take(kind="points", fps=float(fps), names=WALK_POINTS, points=walk_points(params, fps),
                source="marionette walk simulation", meta=meta)
