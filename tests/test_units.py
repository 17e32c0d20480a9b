"""Units (SPEC section 1): values in base units, located errors for missing or wrong units."""

from __future__ import annotations

import math

import pytest

from marionette_lang.compiler import units
from marionette_lang.core.diagnostics import Diagnostics, Span

AT = Span("u.mar", 1, 1, 1, 5)


@pytest.mark.parametrize(("text", "kind", "value"), [
    ("12cm", units.LENGTH, 0.12), ("1.5m", units.LENGTH, 1.5), ("-3mm", units.LENGTH, -0.003),
    ("90deg", units.ANGLE, math.pi / 2), ("1rad", units.ANGLE, 1.0), ("250ms", units.TIME, 0.25),
    ("30fps", units.RATE, 30.0), ("100Hz", units.RATE, 100.0), ("1.2m/s", units.SPEED, 1.2),
    ("12", units.COUNT, 12.0), ("0.9", units.FACTOR, 0.9), ("1e2cm", units.LENGTH, 1.0),
])
def test_values_are_normalised(text: str, kind: str, value: float) -> None:
    diags = Diagnostics()
    assert units.quantity(text, AT, kind, diags) == pytest.approx(value)
    assert not diags.items


@pytest.mark.parametrize(("text", "kind", "code", "hint"), [
    ("12", units.LENGTH, "E020", "12cm"),
    ("12deg", units.LENGTH, "E021", "12cm"),
    ("5furlongs", units.LENGTH, "E022", "m, cm, mm"),
    ("3cm", units.COUNT, "E023", "bare whole number"),
    ("1.5", units.COUNT, "E023", "bare whole number"),
    ("2cm", units.FACTOR, "E021", "`2`"),
])
def test_bad_units_are_reported_with_a_hint(text: str, kind: str, code: str, hint: str) -> None:
    diags = Diagnostics()
    assert units.quantity(text, AT, kind, diags) is None
    [diag] = diags.items
    assert diag.code == code and diag.span == AT
    assert diag.hint is not None and hint in diag.hint
