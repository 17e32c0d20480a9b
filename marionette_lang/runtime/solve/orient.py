"""Whole rotations for segments whose twist is observed, all frames at once.

`twisted`: a segment with a length points exactly at its distal point (the direction is what
the thesis trusts); its twist about that axis is the one that best fits its rigidly attached
points and its hinge children, in closed form. `fitted`: a zero-length segment (std.human's
root, through center_hip's fixed hip links) takes the least-squares rotation of its attached
points (the orthogonal polar factor, as in Kabsch's method), or with one point the rotation
nearest its rest orientation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from marionette_lang.runtime.solve.angles import SIGNS, TINY, Turn, held, hinge, still
from marionette_lang.runtime.solve.branch import second
from marionette_lang.runtime.solve.plan import Hinge, Step
from marionette_lang.runtime.solve.rows import PI_, clip1, cross, norm, select, shortest, some, untransform
from marionette_lang.runtime.solve.tree_walk import Walk

POLAR_STEPS = 40  # Newton steps at most; scaled Newton converges in under ten on sane data


def twisted(step: Step, walk: Walk, d: np.ndarray, ok: np.ndarray) -> Turn:
    """Aim the segment along `d` (parent frame), twisted about its own axis to fit its witnesses.

    From a zero-twist rotation A (the thesis's x, y with z = 0) the rotation is `A Rz'(phi)`; each
    witness votes (cos phi, sin phi), weighted like a point at its distance, and phi is the angle
    of the sum. Frames with no vote keep z = 0.
    """
    if d.shape[-1] != ok.shape[-1]:  # `d` holds one frame when nothing is seen
        d = np.repeat(d, ok.shape[-1], axis=-1)
    aim = held(step, d, axis=2, value=0.0)
    base = aim.rows
    cos = np.zeros(ok.shape)
    sin = np.zeros(ok.shape)
    assert step.vectors is not None
    for k, u in zip(step.rigid, step.vectors, strict=True):
        b = untransform(base, walk.local(k)) * walk.mask[k]
        cos += b[0] * u[0] + b[1] * u[1]
        sin += b[1] * u[0] - b[0] * u[1]
    for h in step.hinges:
        b = untransform(base, walk.local(h.child) - step.length * d)
        c, s = _hinge_twist(h, b, walk.seen[h.child])
        cos += h.weight * c
        sin += h.weight * s
    size = np.sqrt(cos * cos + sin * sin)
    voted = ok & (size > TINY)
    safe = select(voted, size, 1.0)
    c, s = select(voted, cos / safe, 1.0), sin / safe
    rows = base.copy()  # A Rz'(phi): the first two columns turn, the axis stays
    rows[:, 0] = c * base[:, 0] + s * base[:, 1]
    rows[:, 1] = c * base[:, 1] - s * base[:, 0]
    return _from_rows(step, rows, voted, aim)


def _hinge_twist(h: Hinge, b: np.ndarray, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos phi, sin phi) of the twist at which hinge child h reaches its point `b` (zero-twist
    frame, relative to the segment's distal joint); zeros where it cannot tell.

    The child's direction `Rz'(phi)^T b / |b|` must satisfy `. normal == offset`, that is
    r cos(phi - psi) = offset |b|: two solutions, of which the child's limits (else rest) pick one.
    """
    n = h.normal
    size = norm(b)
    p = b[0] * n[0] + b[1] * n[1]
    q = b[1] * n[0] - b[0] * n[1]
    r = np.sqrt(p * p + q * q)
    good = seen & (size > TINY) & (r > TINY * np.maximum(size, 1.0))
    r = select(good, r, 1.0)
    cpsi, spsi = select(good, p / r, 1.0), q / r
    cdelta = clip1(h.offset * size / r)
    sdelta = np.sqrt(1.0 - cdelta * cdelta)
    unit = b / select(good, size, 1.0)
    # Both solutions at once, as the rows of (2, F) arrays, and one `hinge` call on them side by side.
    c = cpsi * cdelta - SIGNS * spsi * sdelta
    s = spsi * cdelta + SIGNS * cpsi * sdelta
    frames = c.shape[-1]
    u = np.empty((3, 2, frames))  # Rz'(phi)^T unit
    u[0], u[1], u[2] = c * unit[0] + s * unit[1], c * unit[1] - s * unit[0], unit[2]
    both = hinge(h.step, u.reshape(3, -1)).angles
    flip = second(h.step, both.reshape(3, 2, frames).transpose(1, 0, 2), (h.step.held,))
    return select(good, select(flip, c[1], c[0]), 0.0), select(good, select(flip, s[1], s[0]), 0.0)


def fitted(step: Step, walk: Walk) -> Turn:
    """The rotation that best carries the step's vectors onto their observed points."""
    fit = _fit(step)
    frames = walk.origin.shape[-1]
    pairs = [walk.local(k) * walk.mask[k] for k in step.rigid]
    # Pairs add their cross products (R (a x b) = Ra x Rb): two points then give a full-rank matrix
    # R M whose polar factor is the rotation, where plain Kabsch would need an SVD of each frame.
    pairs += [cross(pairs[i], pairs[j]) for i, j in fit.crossed]
    matrix = np.zeros((3, 3, frames))
    for v, u in zip(pairs, fit.columns, strict=True):
        matrix += v[:, None] * u
    det = _det(matrix)
    full = det > 1e-9 * np.sqrt((matrix * matrix).sum(axis=(0, 1))) ** 3
    # With every point seen M is the constant sum of u u^T, so R M M^-1 starts Newton at the answer.
    every = np.logical_and.reduce([walk.seen[k] for k in step.rigid])
    start = select(every, np.einsum("ijf,jk->ikf", matrix, fit.m_inv), matrix)
    rows = _polar(select(full, start, _EYE))
    rest = still(step)
    if np.count_nonzero(full) == frames:
        return _from_rows(step, rows, full, rest)
    # One point seen: the rest orientation, turned the shortest way to line it up.
    first = np.zeros((3, frames))
    lined_up = np.zeros((3, frames))
    for v, k, at_rest in reversed(list(zip(pairs, step.rigid, fit.at_rest, strict=False))):
        have = walk.seen[k] & (norm(v) > TINY)
        first = np.where(have, at_rest, first)
        lined_up = np.where(have, v / np.where(have, norm(v), 1.0), lined_up)
    nudge, defined = shortest(first, lined_up)
    one = ~full & defined & (norm(lined_up) > 0.5)
    rows = np.where(full, rows, np.where(one, np.einsum("ijf,jk->ikf", nudge, rest.rows[:, :, 0]), rest.rows))
    return _from_rows(step, rows, full | one, rest)


@dataclass(frozen=True, eq=False)
class _Fit:
    """A fitted step's constants, found once per step rather than on every call."""

    crossed: tuple[tuple[int, int], ...]  # the pairs of rigid points whose cross products count too
    columns: tuple[np.ndarray, ...]  # (1, 3, 1) where each point (then each cross product) sits in the frame
    m_inv: np.ndarray  # (3, 3) the inverse of the sum of their outer products
    at_rest: tuple[np.ndarray, ...]  # (3, 1) each point's unit direction in the rest orientation


@lru_cache(maxsize=256)
def _fit(step: Step) -> _Fit:
    assert step.vectors is not None
    count = len(step.rigid)
    crossed = tuple((i, j) for i in range(count) for j in range(i + 1, count))
    vectors = (*step.vectors, *(np.cross(step.vectors[i], step.vectors[j]) for i, j in crossed))
    rest = still(step).rows[:, :, 0]
    return _Fit(crossed, columns=tuple(u[None, :, None] for u in vectors),
                m_inv=np.linalg.inv(sum(np.outer(u, u) for u in vectors)),
                at_rest=tuple((rest @ u / np.linalg.norm(u))[:, None] for u in step.vectors))


_EYE = np.eye(3)[:, :, None]
_EYE.flags.writeable = False


def _from_rows(step: Step, rows: np.ndarray, known: np.ndarray, fallback: Turn) -> Turn:
    """Angles of known rotations (the branch `second` prefers); `fallback` elsewhere."""
    pair = euler_pair(rows)
    angles = select(second(step, pair), pair[1], pair[0])
    return Turn(select(known, angles, fallback.angles), lambda: select(known, rows, fallback.rows))


def euler_pair(m: np.ndarray) -> np.ndarray:
    """(3, 3, F) -> (2, 3, F): the angles `rotations.matrix_euler` gives (a test pins them equal),
    without its gimbal-lock passes where no frame is near it; then the other triple of the same
    rotation, Rz(z+pi) Ry(pi-y) Rx(x+pi) = Rz(z) Ry(y) Rx(x)."""
    b = np.arcsin(clip1(-m[2, 0]))
    locked = np.hypot(m[0, 0], m[1, 0]) < 1e-9
    if some(locked):
        a = np.where(locked, 0.0, np.arctan2(m[1, 0], m[0, 0]))
        c = np.where(locked, np.arctan2(-m[1, 2], m[1, 1]), np.arctan2(m[2, 1], m[2, 2]))
    else:
        a, c = np.arctan2(m[1, 0], m[0, 0]), np.arctan2(m[2, 1], m[2, 2])
    pair = np.empty((2, 3, m.shape[-1]))
    first = pair[0]
    first[0], first[1], first[2] = -c, -b, -a
    pair[1, 0], pair[1, 1], pair[1, 2] = first[0] + PI_, PI_ - first[1], first[2] + PI_
    return pair


def _det(m: np.ndarray) -> np.ndarray:
    return (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1]) - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
            + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0]))


def _polar(m: np.ndarray) -> np.ndarray:
    """(3, 3, F) the rotation nearest each matrix of positive determinant: the orthogonal factor of
    its polar decomposition, by Newton's iteration X <- (g X + X^-T / g) / 2 with g = |det X|^(-1/3)
    (the scaling makes the first steps count: Higham, "Computing the polar decomposition", 1986)."""
    x = m
    for _ in range(POLAR_STEPS):
        cof = cross(x[:, [1, 2, 0]], x[:, [2, 0, 1]])  # column k: the cross of the two after it
        det = (x[:, 0] * cof[:, 0]).sum(0)  # X^-T = cofactors / det, column by column
        g = np.cbrt(np.abs(det)) ** -1
        nxt = 0.5 * (g * x + cof / (g * det))
        done = np.abs(nxt - x).max() < 1e-15
        x = nxt
        if done:
            break
    return x
