"""Units: every dimensioned number carries its unit (SPEC section 1).

Values are normalised to metres, radians, seconds, frames per second and m/s.
"""

from __future__ import annotations

import math
import re

from lark import Token

from marionette_lang.compiler.syntax import span
from marionette_lang.core.diagnostics import Diagnostics, Span

LENGTH, ANGLE, TIME, RATE, SPEED, FACTOR, COUNT = "length", "angle", "time", "rate", "speed", "factor", "count"

UNITS: dict[str, tuple[str, float]] = {
    "m": (LENGTH, 1.0),
    "cm": (LENGTH, 0.01),
    "mm": (LENGTH, 0.001),
    "deg": (ANGLE, math.pi / 180.0),
    "rad": (ANGLE, 1.0),
    "s": (TIME, 1.0),
    "ms": (TIME, 0.001),
    "fps": (RATE, 1.0),
    "Hz": (RATE, 1.0),
    "m/s": (SPEED, 1.0),
}
EXAMPLES = {LENGTH: "12cm", ANGLE: "90deg", TIME: "0.5s", RATE: "30fps", SPEED: "1.2m/s"}
_NUMBER = re.compile(r"([+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?)(.*)")


def split(text: str) -> tuple[str, str]:
    match = _NUMBER.fullmatch(text)
    if match is None:  # the grammar's NUMBER token guarantees a match
        raise ValueError(text)
    return match.group(1), match.group(2)


def quantity(text: str, span: Span, want: str, diags: Diagnostics) -> float | None:
    """The value of `text` in base units of kind `want`, or None after reporting why not."""
    number, unit = split(text)
    if not math.isfinite(float(number)):
        diags.error("E024", f"`{text}` is out of range", span, "numbers must lie within +/-1.7e308")
        return None
    if want == COUNT:
        if unit or not re.fullmatch(r"[+-]?\d+", number):
            diags.error("E023", f"`{text}` is not a frame count", span,
                        "a frame count is a bare whole number such as `12`")
            return None
        return float(int(number))
    if want == FACTOR:
        if unit:
            diags.error("E021", f"`{text}` has a unit, but a plain factor is expected", span,
                        f"write the bare number `{number}`")
            return None
        return float(number)
    if not unit:
        diags.error("E020", f"`{text}` needs a unit of {want}", span,
                    f"write it with its unit, for example `{number}{_default_unit(want)}`")
        return None
    if unit not in UNITS:
        known = ", ".join(u for u, (k, _) in UNITS.items() if k == want)
        diags.error("E022", f"unknown unit `{unit}` in `{text}`", span, f"units of {want}: {known}")
        return None
    kind, factor = UNITS[unit]
    if kind != want:
        diags.error("E021", f"`{text}` is {_a(kind)}, but {_a(want)} is expected here", span,
                    f"write {_a(want)}, for example `{EXAMPLES[want]}`")
        return None
    value = float(number) * factor
    if abs(value) > MAGNITUDE.get(kind, math.inf):
        # USD stores positions as float32 (up to 3.4e38): beyond these bounds a figure would be
        # written as infinities, or lose all precision long before that.
        diags.error("E024", f"`{text}` is out of range", span,
                    f"{_a(kind)} lies within +/-{MAGNITUDE[kind]:g} {BASE[kind]}")
        return None
    return value


MAGNITUDE = {LENGTH: 1e6, ANGLE: 1e6}  # metres (1000 km) and radians
BASE = {LENGTH: "m", ANGLE: "rad"}


def _default_unit(kind: str) -> str:
    return {LENGTH: "cm", ANGLE: "deg", TIME: "s", RATE: "fps", SPEED: "m/s"}[kind]


def _a(kind: str) -> str:
    return f"an {kind}" if kind[0] in "aeiou" else f"a {kind}"


_KNOWN: dict[str, dict[str, float]] = {}  # kind -> text -> value, for texts that were fine
_KNOWN_MAX = 100_000


def known(want: str) -> dict[str, float]:
    """The values of the texts of kind `want` seen so far (all well-formed): a fast path
    that callers try before `token_quantity`."""
    return _KNOWN.setdefault(want, {})


def token_quantity(path: str, tok: Token, want: str, diags: Diagnostics) -> float | None:
    """`quantity` of a number token, remembered by its text, and with its span made only
    when there is something to report: sources repeat the same few numbers a lot."""
    text = str(tok)
    seen = known(want)
    value = seen.get(text)
    if value is None:
        value = quantity(text, span(path, tok), want, diags)
        if value is not None:
            if len(seen) >= _KNOWN_MAX:
                seen.clear()
            seen[text] = value
    return value
