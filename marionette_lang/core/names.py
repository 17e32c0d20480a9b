"""Did-you-mean hints for unknown names."""

from __future__ import annotations

import difflib
from collections.abc import Callable, Iterable


def did_you_mean(name: str, known: Iterable[str], show: Callable[[str], str] = str) -> str | None:
    """A hint naming the closest known names (each as `show` writes it), or None when nothing is close."""
    close = difflib.get_close_matches(name, sorted(set(known)), n=3, cutoff=0.6)
    if not close:
        return None
    return "did you mean " + " or ".join(f"`{show(c)}`" for c in close) + "?"


def resolve_order(start: str, base_of: Callable[[str], str | None]) -> list[str]:
    """The unresolved ancestors of `start`, root-most first: resolving them before `start` lets a
    long chain of bases (`class c2 : c1`, `pose p2 : p1`, ...) resolve without deep recursion.

    `base_of(n)` is n's base when that still needs resolving, else None. A cycle is left to the
    recursive resolver, entered where the chain closes, so it is reported there as before.
    """
    chain: list[str] = []
    seen = {start}
    n = start
    while (b := base_of(n)) is not None:
        if b in seen:
            return [] if b == start else chain[: chain.index(b) + 1][::-1]
        seen.add(b)
        chain.append(b)
        n = b
    return chain[::-1]


def label_key(label: str) -> str:
    """How a marker's label is matched to a C3D or TRC point's: case ignored, padding stripped and
    a Vicon-style subject prefix (`Daphnee:ASISr`) dropped, as Nexus names the same landmark
    `LASI` whoever wears it."""
    return label.strip().rpartition(":")[2].strip().casefold()
