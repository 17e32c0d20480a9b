"""What every sampled motion source shares: its start frame and offset, its gaps, its limits.

Takes (compiler.motion), walks (compiler.walk_options) and tracked takes (compiler.tracked_take)
are all angles at consecutive samples, and are checked the same way. The checks live apart from
compiler.motion so that walk_options can use them without importing motion back.
"""

from __future__ import annotations

import math

import numpy as np
from lark import Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.syntax import child, span, subtrees
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import Body


class SampleChecks:
    """The checks, reporting into `diags`; `clamp` (--clamp) holds frames outside the limits instead of failing."""

    def __init__(self, diags: Diagnostics, clamp: bool):
        self.diags, self.clamp = diags, clamp

    def start_frame(self, path: str, part: Tree) -> int | None:
        start = next((t for t in subtrees(part) if t.data == "start_at"), None)
        if start is None:
            return 0
        value = units.token_quantity(path, start.children[0], units.COUNT, self.diags)
        return None if value is None else int(value)

    def filled(self, data: np.ndarray, label: str, names: tuple[str, ...], where: Span,
               never_seen: float = 0.0) -> np.ndarray:
        """Fill NaN samples along frames by linear interpolation, holding at the ends; report what was filled.
        A channel missing throughout takes `never_seen` (NaN keeps a point unobserved for the solver)."""
        flat = data.reshape(len(data), -1)
        missing = np.isnan(flat)
        if not missing.any():
            return data
        out = flat.copy()
        t = np.arange(len(flat), dtype=np.float64)
        for c in np.flatnonzero(missing.any(axis=0)):
            good = ~missing[:, c]
            out[:, c] = np.interp(t, t[good], flat[good, c]) if good.any() else never_seen
        bad_frames = np.flatnonzero(missing.any(axis=1))
        channel = int(np.flatnonzero(missing.any(axis=0))[0]) // 3
        self.diags.warning("W090", f"take `{label}`: {int(missing.sum())} missing samples in {len(bad_frames)} "
                           f"frames (first: frame {bad_frames[0]}, `{names[min(channel, len(names) - 1)]}`) "
                           "filled by interpolating between the samples around them", where,
                           "a channel missing throughout is held at 0 (angles) or left unobserved (points)")
        return out.reshape(data.shape)

    def offset_frames(self, path: str, part: Tree) -> int | None:
        """`offset N` syncs a recording: its first N scene frames (N / fps seconds) are skipped, so that
        moment plays at the start frame. 0 without one."""
        item = child(part, "take_offset")
        if item is None:
            return 0
        value = units.token_quantity(path, item.children[0], units.COUNT, self.diags)
        if value is not None and value < 0:
            self.diags.error("E023", "an offset cannot be negative", span(path, item.children[0]),
                             "an offset skips the recording's first frames; `from N` starts the take later")
            return None
        return None if value is None else int(value)

    def skip(self, path: str, part: Tree, offset: int, what: str, samples: int, rate: float,
             fps: float) -> int | None:
        """The offset in samples of the take's `rate`, to the nearest sample: the recording's own
        resolution, and no second interpolation of the samples. Past the last sample is an error."""
        skip = offset * rate / fps
        if skip > samples - 1 + 1e-9:
            item = child(part, "take_offset")
            self.diags.error("E124", f"{what}: offset {offset} skips {offset / fps:g}s, past its end at "
                             f"{(samples - 1) / rate:g}s", None if item is None else span(path, item),
                             f"an offset of at most {math.floor((samples - 1) * fps / rate + 1e-9)} fits")
            return None
        return min(math.floor(skip + 0.5), samples - 1)

    def length_warnings(self, warnings: tuple, what: str, where: Span) -> None:
        for w in warnings:
            self.diags.warning("W091", f"{what}: segment `{w.segment}` measures {w.measured * 100:.1f}cm at frame "
                               f"{w.frame}, not its {w.template * 100:.1f}cm ({w.frames} frames stray)", where,
                               "the thesis's check: points that do not keep segment lengths mis-pose the body")

    def within_limits(self, angles: np.ndarray, body: Body, what: str, where: Span, start: int = 0,
                      rate: float = 1.0) -> np.ndarray | None:
        """Limits hold on every frame of a take or walk, as on every generated frame of a script: a
        frame outside is an error, or held to the limit with one warning under --clamp."""
        from marionette_lang.runtime.curves import hold_limits

        held, outside, broken = hold_limits(angles, body)
        if not outside.any() and not broken.any():
            return angles
        if outside.any():
            f, s, a = (int(v) for v in np.argwhere(outside)[0])
            seg = body.segments[s]
            lo, hi = seg.limits[a] or (0.0, 0.0)
            detail = (f"`{seg.name}` {'xyz'[a]} is {np.degrees(angles[f, s, a]):.1f}deg at {_when(f, start, rate)}, "
                      "outside "
                      f"{np.degrees(lo):g}deg..{np.degrees(hi):g}deg")
        else:
            f, s = (int(v) for v in np.argwhere(broken)[0])
            lock = body.segments[s].lock
            assert lock is not None
            detail = (f"`{body.segments[s].name}` {'xyz'[lock.axis]} is not held at 0 at {_when(f, start, rate)} "
                      "although "
                      f"its lock's condition ({'xyz'[lock.cond_axis]} > {np.degrees(lock.threshold):g}deg) fails")
        frames = int((outside.any(axis=2).any(axis=1) | broken.any(axis=1)).sum())
        if not self.clamp:
            self.diags.error("E096", f"{what}: {detail} ({frames} frames leave the limits)", where,
                             "pass --clamp to hold them at the limits, or change the motion")
            return None
        self.diags.warning("W096", f"{what}: {detail}; held at the limits on {frames} frames", where)
        return held


def _when(sample: int, start: int, rate: float) -> str:
    """A sample of a take or walk in scene terms: its scene frame, and the sample when they differ."""
    frame = start + sample / rate
    shown = f"scene frame {frame:g}"
    return shown if rate == 1.0 and start == 0 else f"{shown} (sample {sample})"
