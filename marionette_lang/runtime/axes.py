"""The axes renderer (issue 17, the thesis's): each segment's coordinate frame as three short lines
from its proximal joint along its local +X, +Y and +Z (section 5: +Z runs along the segment,
+X points forward in the anatomical position). Pure numpy, in the joints' frames."""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import Body

MIN_LENGTH, MAX_LENGTH = 0.04, 0.15  # metres: an axis line is the segment's radius x 1.5, within these


def axis_length(radius: float) -> float:
    return float(np.clip(1.5 * radius, MIN_LENGTH, MAX_LENGTH))


def axes_local(body: Body) -> tuple[np.ndarray, np.ndarray]:
    """(S, 4, 2, 3) line ends: for every segment s, first (0) its bone, from the origin of its frame
    to (0, 0, length), drawn faint so the triads read as a figure, then (1 + a) axis a, from the
    origin to `axis_length(radius) * e_a`; and (S,) the segment of each (every segment, the root too)."""
    count = len(body.segments)
    lengths = np.array([axis_length(s.radius) for s in body.segments])
    ends = np.zeros((count, 4, 2, 3))
    ends[:, 0, 1, 2] = [s.length for s in body.segments]
    for a in range(3):
        ends[:, 1 + a, 1, a] = lengths
    return ends, np.arange(count)
