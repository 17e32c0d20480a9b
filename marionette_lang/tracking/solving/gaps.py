"""Filling occluded points from history and anatomy (thesis ch. 5; docs/gap-filling.md).

A short gap is bridged by history alone: a cubic spline through the samples seen on either
side. Over a longer gap a free spline drifts, so anatomy takes over. For a middle joint (the
elbow between shoulder and wrist) the two bones fix the joint to a circle around the
shoulder-wrist axis; the gap's history picks the point on it: the bone lengths and the swivel
angle around the axis are splined across the gap from the samples on either side, and the
swivel is kept within the arc seen there (the bend direction) and the flexion within limits.
Skin markers slide, so their "bone lengths" vary by a centimetre or more over a take: lengths
are taken from the gap's own surroundings unless fixed ones are given. A point with a rigid
partner keeps the median distance seen between them. Every filled stretch is reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from marionette_lang.core.ir import AXES, Body
from marionette_lang.runtime.vectors import unit

HISTORY, TWO_BONE, RIGID, UNFILLED = "history", "two-bone", "rigid", "unfilled"


@dataclass(frozen=True)
class Chain:
    """Two bones meeting at a middle joint: proximal -> middle -> distal (shoulder, elbow, wrist).

    lengths: "history" (each gap's surroundings: right for skin markers), "median" (over all
    frames where the three are seen) or fixed (upper, lower) metres. flexion: the allowed bend
    between the bones in radians, 0 straight. swivel_margin: how far past the swivel angles
    seen around a gap the filled joint may turn.
    """

    proximal: str
    middle: str
    distal: str
    lengths: str | tuple[float, float] = "history"
    flexion: tuple[float, float] = (0.0, math.pi)
    swivel_margin: float = math.radians(15)

    def __post_init__(self) -> None:
        if isinstance(self.lengths, str) and self.lengths not in ("history", "median"):
            raise ValueError(f"chain lengths `{self.lengths}`: expected history, median or (upper, lower)")
        if not isinstance(self.lengths, str) and not (len(self.lengths) == 2 and min(self.lengths) > 0):
            raise ValueError(f"chain lengths {self.lengths}: expected two positive lengths in metres")
        if not 0 <= self.flexion[0] <= self.flexion[1] <= math.pi:
            raise ValueError(f"flexion {self.flexion}: expected 0 <= low <= high <= pi radians")

    @classmethod
    def from_body(cls, body: Body, segment: str, proximal: str, middle: str, distal: str,
                  axis: str = "y") -> Chain:
        """Bone lengths and flexion range of `segment` (the forearm) and its parent, from a Body."""
        seg = body.segments[body.index(segment)]
        if seg.parent < 0:
            raise ValueError(f"`{segment}` has no parent bone")
        limit = seg.limits[AXES.index(axis)]
        lo, hi = (0.0, math.pi) if limit is None else limit
        flexion = (0.0, max(-lo, hi)) if lo <= 0 <= hi else (min(abs(lo), abs(hi)), max(abs(lo), abs(hi)))
        return cls(proximal, middle, distal, (body.segments[seg.parent].length, seg.length), flexion)


@dataclass(frozen=True)
class Anatomy:
    """What is known about the points: two-bone chains and rigid pairs (by point name)."""

    chains: tuple[Chain, ...] = ()
    rigid: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Gap:
    """Frames start..stop-1 of one point, and how they were filled (or why not)."""

    point: str
    start: int
    stop: int
    method: str
    note: str = ""

    @property
    def frames(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True, eq=False)
class FillReport:
    gaps: tuple[Gap, ...]
    distances: dict[tuple[str, str], float] = field(default_factory=dict)  # rigid pairs' medians

    def frames(self, method: str) -> int:
        return sum(g.frames for g in self.gaps if g.method == method)

    @property
    def unfilled(self) -> tuple[Gap, ...]:
        return tuple(g for g in self.gaps if g.method == UNFILLED)

    def summary(self) -> str:
        counts = ", ".join(f"{self.frames(m)} by {m}" for m in (HISTORY, TWO_BONE, RIGID, UNFILLED) if self.frames(m))
        return f"{len(self.gaps)} gap{'s' * (len(self.gaps) != 1)}: {counts or 'none'} (frames)"


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))


def _context(seen_at: np.ndarray, start: int, stop: int, k: int) -> np.ndarray:
    """Up to k seen frames on each side of start..stop-1 (seen_at: sorted seen frame numbers)."""
    lo, hi = np.searchsorted(seen_at, start), np.searchsorted(seen_at, stop)
    return np.concatenate((seen_at[max(lo - k, 0):lo], seen_at[hi:hi + k]))


def _predict(at: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """History across a gap: a cubic spline (linear with under 4 samples); held past one side."""
    if len(at) == 1 or at[-1] < query[0] or at[0] > query[-1]:
        return np.repeat(values[[np.argmin(np.abs(at - query[0]))]], len(query), axis=0)
    if len(at) >= 4:  # the spline through the context, as polynomial pieces: scipy's object costs 0.3 ms a gap
        return _spline(at, values, query)
    return np.stack([np.interp(query, at, v) for v in np.moveaxis(values, 0, -1).reshape(-1, len(at))],
                    axis=-1).reshape(len(query), *values.shape[1:])


def _spline(at: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """A natural cubic spline through (at, values) evaluated at query: one small tridiagonal solve."""
    t = at.astype(np.float64)
    y = values.reshape(len(t), -1)
    h = np.diff(t)
    n = len(t)
    a = np.zeros((n, n))
    rhs = np.zeros((n, y.shape[1]))
    a[0, 0] = a[-1, -1] = 1.0
    i = np.arange(1, n - 1)
    a[i, i - 1], a[i, i], a[i, i + 1] = h[:-1], 2 * (h[:-1] + h[1:]), h[1:]
    slope = np.diff(y, axis=0) / h[:, None]
    rhs[1:-1] = 6 * (slope[1:] - slope[:-1])
    m = np.linalg.solve(a, rhs)  # second derivatives at the knots
    k = np.clip(np.searchsorted(t, query) - 1, 0, n - 2)
    u, w = (query - t[k])[:, None], (t[k + 1] - query)[:, None]
    hk = h[k][:, None]
    out = (m[k] * w**3 + m[k + 1] * u**3) / (6 * hk)
    out += (y[k] / hk - m[k] * hk / 6) * w + (y[k + 1] / hk - m[k + 1] * hk / 6) * u
    return out.reshape(len(query), *values.shape[1:])


def _frame(a: np.ndarray, c: np.ndarray, axis0: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per frame: the proximal-distal axis u and a swivel basis e1, e2 around it.

    e1 is `ref` (perpendicular to `axis0`) carried by the smallest rotation that takes axis0 to
    u, so the basis turns with the limb without twisting; a lab-fixed reference projected onto
    the plane would spin wherever the axis swings past it (measured: 250 mm errors)."""
    u = unit(c - a)
    cos, w = np.sum(u * axis0, axis=-1, keepdims=True), np.cross(axis0, u)
    e1 = cos * ref + np.cross(w, ref) + w * (np.sum(w * ref, axis=-1, keepdims=True) / np.maximum(1 + cos, 1e-9))
    e1 = unit(e1 - np.sum(u * e1, axis=-1, keepdims=True) * u)
    return u, e1, np.cross(u, e1)


def two_bone(a: np.ndarray, c: np.ndarray, upper: np.ndarray, lower: np.ndarray, swivel: np.ndarray,
             axis0: np.ndarray, ref: np.ndarray,
             flexion: tuple[float, float] = (0.0, math.pi)) -> tuple[np.ndarray, np.ndarray]:
    """Middle joints (F, 3) from proximal a and distal c: `upper` from a, `lower` from c, at
    `swivel` radians around the a-c axis from `ref` (see `_frame`). Where the distance a-c needs a bend
    outside `flexion` (or cannot be reached), the bend is clamped and only `upper` is kept;
    the second result marks those frames."""
    u, e1, e2 = _frame(a, c, axis0, ref)
    d2 = np.sum((c - a) ** 2, axis=-1)
    cos_bend = (upper**2 + lower**2 - d2) / (2 * upper * lower)  # bend = interior angle at the joint
    held = np.clip(cos_bend, -math.cos(flexion[0]), -math.cos(flexion[1]))
    reach = np.sqrt(np.maximum(upper**2 + lower**2 - 2 * upper * lower * held, 1e-18))
    cos_a = np.clip((upper**2 + reach**2 - lower**2) / (2 * upper * reach), -1.0, 1.0)
    out = np.cos(swivel)[:, None] * e1 + np.sin(swivel)[:, None] * e2
    joint = a + upper[:, None] * (cos_a[:, None] * u + np.sqrt(1 - cos_a**2)[:, None] * out)
    return joint, ~np.isclose(held, cos_bend, rtol=0, atol=1e-12)


def _fill_chain(pts: np.ndarray, chain: Chain, ia: int, ib: int, ic: int, start: int, stop: int,
                seen_at: np.ndarray, k: int, median: tuple[float, float]) -> str | None:
    """Fill frames start..stop-1 of the middle joint; None if there is no history to follow."""
    ctx = _context(seen_at, start, stop, k)
    if len(ctx) == 0:
        return None
    a, b, c = pts[ctx, ia], pts[ctx, ib], pts[ctx, ic]
    near = ctx[np.argmin(np.abs(ctx - start))]
    axis0 = unit(pts[near, ic] - pts[near, ia])
    ref = unit(pts[near, ib] - pts[near, ia])
    _, e1, e2 = _frame(a, c, axis0, ref)
    arm = b - a
    swivel = np.unwrap(np.arctan2(np.sum(arm * e2, -1), np.sum(arm * e1, -1)))
    t = np.arange(start, stop)
    lo, hi = swivel.min() - chain.swivel_margin, swivel.max() + chain.swivel_margin
    swivel_t = np.clip(_predict(ctx, swivel, t), lo, hi)
    if chain.lengths == "history":
        seen = np.stack((np.linalg.norm(arm, axis=-1), np.linalg.norm(c - b, axis=-1)), axis=-1)
        lengths = _predict(ctx, seen, t)
        upper, lower = lengths[:, 0], lengths[:, 1]
    else:
        fixed = chain.lengths if isinstance(chain.lengths, tuple) else median
        upper, lower = np.full(len(t), float(fixed[0])), np.full(len(t), float(fixed[1]))
    pts[t, ib], clamped = two_bone(pts[t, ia], pts[t, ic], upper, lower, swivel_t, axis0, ref,
                                      chain.flexion)
    source = chain.lengths if isinstance(chain.lengths, str) else "the model"
    note = f"between {chain.proximal} and {chain.distal}, lengths from {source}"
    return note + (f"; {int(clamped.sum())} frames at the flexion limit or out of reach" if clamped.any() else "")


def _fill_rigid(pts: np.ndarray, j: int, partners: list[tuple[int, float]], start: int, stop: int,
                k: int) -> bool:
    """Each seen partner's offset followed from history, then held at the pair's median distance."""
    t = np.arange(start, stop)
    guesses, weights = np.zeros((len(t), 3)), np.zeros(len(t))
    for p, _ in partners:
        both = np.flatnonzero(np.isfinite(pts[:, j, 0]) & np.isfinite(pts[:, p, 0]))
        ctx, here = _context(both, start, stop, k), np.isfinite(pts[t, p, 0])
        if len(ctx) and here.any():
            offset = _predict(ctx, pts[ctx, j] - pts[ctx, p], t)
            guesses[here] += pts[t[here], p] + offset[here]
            weights += here
    if not weights.all():
        return False
    guess = guesses / weights[:, None]
    for _ in range(8):  # alternating projections onto each seen partner's sphere
        for p, dist in partners:
            here = np.isfinite(pts[t, p, 0])[:, None]
            guess = np.where(here, pts[t, p] + dist * unit(guess - pts[t, p]), guess)
    pts[t, j] = guess
    return True


def _chains(pts: np.ndarray, seen0: np.ndarray, where: dict[str, int], chains: tuple[Chain, ...], longest: int,
            k: int) -> list[Gap]:
    done: list[Gap] = []
    for ch in chains:
        ia, ib, ic = where[ch.proximal], where[ch.middle], where[ch.distal]
        all3 = seen0[:, ia] & seen0[:, ib] & seen0[:, ic]
        if ch.lengths == "median" and not all3.any():
            continue
        spans = np.stack((pts[all3, ib] - pts[all3, ia], pts[all3, ic] - pts[all3, ib]))
        upper, lower = np.median(np.linalg.norm(spans, axis=-1), axis=1) if all3.any() else (np.nan, np.nan)
        seen_at = np.flatnonzero(np.isfinite(pts[:, [ia, ib, ic], 0]).all(axis=1))
        for s, e in _runs(np.isnan(pts[:, ib, 0])):
            ends = np.isfinite(pts[s:e, ia, 0]) & np.isfinite(pts[s:e, ic, 0])
            for s2, e2 in _runs(ends) if e - s <= longest else []:
                note = _fill_chain(pts, ch, ia, ib, ic, s + s2, s + e2, seen_at, k, (upper, lower))
                if note is not None:
                    done.append(Gap(ch.middle, s + s2, s + e2, TWO_BONE, note))
    return done


def _rigid(pts: np.ndarray, names: tuple[str, ...], distances: dict[tuple[str, str], float], longest: int,
           k: int) -> list[Gap]:
    done: list[Gap] = []
    where = {n: i for i, n in enumerate(names)}
    for j, name in enumerate(names):
        partners = [(where[b if a == name else a], d) for (a, b), d in distances.items() if name in (a, b)]
        for s, e in _runs(np.isnan(pts[:, j, 0])) if partners else []:
            ends = np.any([np.isfinite(pts[s:e, p, 0]) for p, _ in partners], axis=0)
            for s2, e2 in _runs(ends) if e - s <= longest else []:
                if _fill_rigid(pts, j, partners, s + s2, s + e2, k):
                    label = ", ".join(names[p] for p, _ in partners)
                    done.append(Gap(name, s + s2, s + e2, RIGID, f"kept at the median distance from {label}"))
    return done


def _history(pts: np.ndarray, seen: np.ndarray, name: str, j: int, longest: int, k: int, final: bool) -> list[Gap]:
    """Spline interior gaps up to `longest` frames; on the final pass, report what is left."""
    done: list[Gap] = []
    at, frames = np.flatnonzero(seen), len(seen)
    for s, e in _runs(~seen):
        if s > 0 and e < frames and e - s <= longest and len(at):
            ctx = _context(at, s, e, k)
            pts[s:e, j] = _predict(ctx, pts[ctx, j], np.arange(s, e))
            done.append(Gap(name, s, e, HISTORY, "longer than short_gap; no anatomy applied" if final else ""))
        elif final:
            why = ("never seen" if not len(at) else "no samples on one side and no anatomy to follow"
                   if s == 0 or e == frames else f"longer than max_gap ({longest} frames)")
            done.append(Gap(name, s, e, UNFILLED, why))
    return done


def fill_gaps(points: np.ndarray, fps: float, names: tuple[str, ...], model: Anatomy = Anatomy(), *,
              short_gap: float = 0.2, max_gap: float | None = None, context: int = 4) -> tuple[np.ndarray, FillReport]:
    """Fill NaN gaps in (F, N, 3) points; returns the filled copy and what was done.

    Gaps up to `short_gap` seconds (0.2 s: where, on real arm markers, the two-bone fill starts to
    beat the spline) are splined from `context` samples each side, first, so anatomy can lean
    on briefly hidden neighbours; longer ones use the model (chains, then
    rigid pairs), then plain history up to `max_gap` seconds (None: any length). A gap with no
    samples on one side is filled only by anatomy; whatever is left stays NaN and is reported.
    """
    pts = np.array(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] != len(names):
        raise ValueError(f"points must be frames x {len(names)} points x 3, not {pts.shape}")
    where = {n: i for i, n in enumerate(names)}
    wanted = {n for ch in model.chains for n in (ch.proximal, ch.middle, ch.distal)}
    wanted |= {n for pair in model.rigid for n in pair}
    if wanted - set(where):
        raise KeyError(f"the model names points not given: {', '.join(sorted(wanted - set(where)))}")
    longest = pts.shape[0] if max_gap is None else round(max_gap * fps)
    short = min(max(round(short_gap * fps), 0), longest)
    seen0 = np.isfinite(pts).all(axis=2)
    pts[~seen0] = np.nan
    done = [g for j, n in enumerate(names) for g in _history(pts, seen0[:, j], n, j, short, context, final=False)]
    done += _chains(pts, seen0, where, model.chains, longest, context)
    distances: dict[tuple[str, str], float] = {}
    for a, b in model.rigid:
        both = seen0[:, where[a]] & seen0[:, where[b]]
        if both.any():
            distances[(a, b)] = float(np.median(np.linalg.norm(pts[both, where[a]] - pts[both, where[b]], axis=-1)))
    done += _rigid(pts, names, distances, longest, context)
    for j, name in enumerate(names):
        done += _history(pts, np.isfinite(pts[:, j, 0]), name, j, longest, context, final=True)
    done.sort(key=lambda g: (where[g.point], g.start))
    return pts, FillReport(tuple(done), distances)
