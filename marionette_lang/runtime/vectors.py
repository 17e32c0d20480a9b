"""Vector helpers shared by the runtime and by tracking's solving."""

from __future__ import annotations

import numpy as np


def unit(v: np.ndarray, zero: float = 0.0) -> np.ndarray:
    """Unit vectors along the last axis. A zero vector gives `zero` in every component: 0 keeps it zero
    (a zero-length segment has no direction), NaN makes it unseen like a hidden point. NaN stays NaN."""
    v = np.asarray(v, dtype=np.float64)
    norm = np.broadcast_to(np.linalg.norm(v, axis=-1, keepdims=True), v.shape)
    return np.divide(v, norm, out=np.full(v.shape, zero), where=norm != 0)
