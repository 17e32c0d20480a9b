"""The state one step of the walk down the tree sees, shared by the solver and its orienting steps."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marionette_lang.runtime.solve.rows import untransform


@dataclass(eq=False)
class Walk:
    """What a step sees: the observed points and its parent's solved frame, in rows (solve.rows)."""

    points: np.ndarray  # (S, 3, F), zero where unobserved
    seen: np.ndarray  # (S, F) bool
    mask: np.ndarray  # (S, F) 1.0 where seen, else 0.0
    turn: np.ndarray | None  # (3, 3, F) the parent's world rotation; None for the root
    origin: np.ndarray  # (3, F) the proximal joint

    def local(self, k: int) -> np.ndarray:
        """Point k relative to the proximal joint, in the parent's frame (meaningless where unseen)."""
        v = self.points[k] - self.origin
        return v if self.turn is None else untransform(self.turn, v)
