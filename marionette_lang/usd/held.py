"""Time samples that carry news only: an attribute's values over the scene's frames, with a still
value written once as the default and the frames inside a run of equal values left out (docs/usd.md,
"Still values are written once"). The cloud's joint Xforms are written this way."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pxr import Sdf

from marionette_lang.usd.specs import attr


@dataclass(frozen=True)
class Held:
    """An attribute's values over the frames, less the frames that carry no news: a value that
    never changes is written once, as the default; otherwise a sample at the first and last
    frame and wherever the value differs from the frame before or after, since interpolating
    between two equal samples gives that value at every frame between them."""

    default: object | None
    keep: np.ndarray  # (F,) bool: the frames sampled (none when `default` is set)
    values: list[object]  # the sampled frames' values


def still(values: np.ndarray) -> np.ndarray:
    """(J,) bool: which rows of `values` (J, F, k) hold one value over all frames."""
    return np.all(values[:, 1:] == values[:, :-1], axis=(1, 2))


def held_all(values: np.ndarray, to_vt: Callable[[np.ndarray], Sequence[object]],
             rows: Sequence[int] | None = None) -> list[Held]:
    """`values` (J, F, k), one row of frames per joint, as a `Held` each (or for `rows` only, in
    their order); `to_vt` makes a Vt array."""
    if rows is not None:
        values = values[np.asarray(rows, dtype=np.int64)]
    same = np.all(values[:, 1:] == values[:, :-1], axis=2)  # (J, F - 1)
    constant = same.all(axis=1)
    keep = np.ones(values.shape[:2], dtype=bool)
    keep[:, 1:-1] = ~(same[:, :-1] & same[:, 1:])
    firsts, none = to_vt(values[:, 0]), np.zeros(values.shape[1], dtype=bool)
    return [Held(firsts[j], none, []) if constant[j] else Held(None, keep[j], list(to_vt(values[j][keep[j]])))
            for j in range(len(values))]


def write_held(layer: Sdf.Layer, prim: Sdf.PrimSpec, name: str, type_name: Sdf.ValueTypeName, value: Held,
               times: np.ndarray) -> None:
    """The attribute on `prim`: its default, or its kept samples at those of `times` (the frames)."""
    spec = attr(prim, name, type_name, value.default)
    if value.default is not None:
        return
    set_sample, path = layer.SetTimeSample, spec.path
    for t, v in zip(times[value.keep].tolist(), value.values, strict=True):
        set_sample(path, t, v)
