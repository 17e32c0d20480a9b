"""The solver's array layout: vectors are (3, F), rotations (3, 3, F), each component's frames
contiguous (the layout fk.py keeps its transforms in), so every operation is a few passes over
long rows. Rotations are built from cosines and sines the solver already has: trigonometry is
the costly part of each step, and a direction gives them without it.

Two regimes shape the helpers here. Long takes: rows are cut into `blocks`, so temporaries stay
small. One frame (live tracking): each numpy call's fixed cost is all there is, so the helpers
take the cheapest call that gives the same numbers: `count_nonzero` for `any`/`all`, `np.array`
for `np.stack`, one-element arrays for constants (`one`).
"""

from __future__ import annotations

import math

import numpy as np

TAU = 2.0 * math.pi
Num = np.ndarray | float
BLOCK = 1 << 17  # values a row of temporaries holds at most (solve works on blocks of frames)


def blocks(count: int, width: int) -> list[slice]:
    """Slices of range(count), each `width` * its length <= BLOCK values (at least one item).

    Long runs are cut so that each operation's temporaries stay in cache: allocating fresh memory
    for them, page by page, costs more here than the arithmetic on it.
    """
    step = max(1, BLOCK // width)
    return [slice(i, i + step) for i in range(0, count, step)]


def one(x: float) -> np.ndarray:
    """x as a (read-only) one-element array. It broadcasts like the float, but an operation with a
    Python float spends about as long converting it as computing on one frame."""
    out = np.array([x])
    out.flags.writeable = False
    return out


PI_, TAU_ = one(math.pi), one(TAU)


def take(a: np.ndarray, index: np.ndarray) -> np.ndarray:
    """a[index], as a view where the index is one row (a block of long rows): no copy to make."""
    return a[index[0]:index[0] + 1] if len(index) == 1 else a[index]


def rotation_rows(cx: Num, sx: Num, cy: Num, sy: Num, cz: Num, sz: Num, frames: int) -> np.ndarray:
    """(3, 3, F) `Rz(z) Ry(y) Rx(x)` from the angles' cosines and sines.

    The same matrix as `rotations.euler_matrices` (a test pins them equal), which takes the
    angles themselves; the sines are negated here as there (clockwise rotations: n = -s). Rows 0
    and 1 are `z * (cy, ny nx, ny cx) + w * (0, cx, -nx)` with z = (cz, nz) and w = (-nz, cz):
    both rows at once, each entry the same products in the same order as written out one by one.
    """
    nx, ny, nz = -sx, -sy, -sz
    z = np.array([cz, nz]).reshape(2, -1)
    w = np.array([sz, cz]).reshape(2, -1)  # -nz is sz itself
    zy = z * ny
    out = np.empty((3, 3, frames))
    out[:2, 0] = z * cy
    out[:2, 1] = zy * nx + w * cx
    out[:2, 2] = zy * cx - w * nx
    out[2, 0] = sy  # -(-sin y)
    out[2, 1] = cy * nx
    out[2, 2] = cy * cx
    return out


def angle_rows(angles: np.ndarray) -> np.ndarray:
    """(3, F) angles -> (3, 3, F) rotations, through their cosines and sines."""
    c, s = np.cos(angles), np.sin(angles)
    return rotation_rows(c[0], s[0], c[1], s[1], c[2], s[2], angles.shape[-1])


def constant(angles: np.ndarray, frames: int) -> np.ndarray:
    """(3, 3, F) one rotation for every frame."""
    return np.repeat(angle_rows(np.asarray(angles, dtype=np.float64)[:, None]), frames, axis=2)


def untransform(turn: np.ndarray, v: np.ndarray) -> np.ndarray:
    """turn^T v for each frame: a world vector in the frame `turn` describes."""
    return np.einsum("jif,jf->if", turn, v)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for each frame."""
    return np.einsum("ijf,jkf->ikf", a, b)


def select(mask: np.ndarray, a: Num, b: Num) -> Num:
    """np.where(mask, a, b), skipping the pass when the mask is uniform (the usual case)."""
    count = np.count_nonzero(mask)
    if count == 0:
        return b
    if count == mask.size:
        return a
    return np.where(mask, a, b)


def every(mask: np.ndarray) -> bool:
    """mask.all(), without its fixed cost (several times that of `count_nonzero`)."""
    return np.count_nonzero(mask) == mask.size


def some(mask: np.ndarray) -> bool:
    """mask.any(), likewise."""
    return np.count_nonzero(mask) > 0


def clip1(a: np.ndarray) -> np.ndarray:
    """np.clip(a, -1, 1), in two ufunc calls: np.clip's dispatch costs more than the clipping."""
    return np.minimum(np.maximum(a, -1.0), 1.0)


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    t = a + PI_
    return t - TAU_ * np.floor(t / TAU_) - PI_


def norm(v: np.ndarray) -> np.ndarray:
    """(F,) lengths of (3, F) vectors."""
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def shortest(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3, 3, F) the smallest rotations taking unit vectors a to b (Rodrigues), and where defined."""
    k = cross(a, b)
    c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    defined = c > -1.0 + 1e-9
    skew = np.zeros((3, 3, a.shape[-1]))
    skew[0, 1], skew[0, 2], skew[1, 2] = -k[2], k[1], -k[0]
    skew[1, 0], skew[2, 0], skew[2, 1] = k[2], -k[1], k[0]
    scale = 1.0 / np.where(defined, 1.0 + c, 1.0)
    out = skew + compose(skew, skew) * scale
    out[0, 0] += 1.0
    out[1, 1] += 1.0
    out[2, 2] += 1.0
    return out, defined
