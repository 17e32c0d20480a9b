"""Stick figures: one line per segment from its proximal joint to its distal end.

The thesis's handless, footless variant (made for the walk simulation) drops the
segments whose names end in `hand` or `foot`, so any class that names its extremities
that way (std.human does) gets it. Segments of zero length draw nothing.
"""

from __future__ import annotations

import numpy as np

from marionette_lang.core.ir import Body


def stick_segments(body: Body, handless: bool = False, footless: bool = False) -> np.ndarray:
    """Indices of the segments drawn as sticks."""
    keep = []
    for i, seg in enumerate(body.segments):
        if seg.length <= 0:
            continue
        if handless and seg.name.endswith("hand"):
            continue
        if footless and seg.name.endswith("foot"):
            continue
        keep.append(i)
    return np.array(keep, dtype=np.int64)


def stick_local(body: Body, segments: np.ndarray) -> np.ndarray:
    """(S, 2, 3) each stick's two ends in its segment's frame: the origin and (0, 0, length)."""
    out = np.zeros((len(segments), 2, 3))
    out[:, 1, 2] = [body.segments[i].length for i in segments.tolist()]
    return out
