"""`light { direction X Y Z  colour "#rrggbb"  ambient 35%  off }` (issue 17): how the cloud is lit.

A scene's light blocks apply to all its figures; a figure's own override them option by option,
as style blocks do. Problems are the style codes: E072 an unknown option, E073 a bad value.
"""

from __future__ import annotations

import math
from dataclasses import replace

from lark import Token, Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.styles import HEX, srgb_to_linear
from marionette_lang.compiler.syntax import span
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Light
from marionette_lang.core.names import did_you_mean

OPTIONS = ("direction", "colour", "color", "ambient", "off", "on")
_EXAMPLES = {"direction": "for example `direction -1 0.6 -1.2` (the way the light travels; +Z is up)",
             "colour": 'for example `colour "#fff4e0"`', "ambient": "for example `ambient 35%`"}


def read_lights(diags: Diagnostics, path: str, blocks: list[Tree], base: Light) -> Light:
    """Apply `blocks` (light trees, in source order) over `base`."""
    light = base
    for block in blocks:
        for opt in block.children:
            if isinstance(opt, Tree):
                light = _option(diags, path, opt, light)
    return light


def _option(diags: Diagnostics, path: str, opt: Tree, light: Light) -> Light:
    name_tok, *values = opt.children
    name = str(name_tok)
    where = span(path, opt)
    if name not in OPTIONS:
        diags.error("E072", f"unknown option `{name}` of light", span(path, name_tok),
                    did_you_mean(name, OPTIONS) or "options of light: direction, colour, ambient, off")
        return light
    texts = [str(v) for v in values if isinstance(v, Token)]
    if name in ("off", "on"):
        if texts:
            diags.error("E073", f"`{name}` takes no value", where, f"write just `{name}`")
            return light
        return replace(light, on=name == "on")
    name = "colour" if name == "color" else name
    if name == "direction":
        return _direction(diags, texts, where, light)
    if len(texts) != 1:
        diags.error("E073", f"`{name}` takes one value", where, _EXAMPLES[name])
        return light
    value = texts[0]
    if name == "colour":
        if not HEX.fullmatch(value):
            diags.error("E073", f"`{value}` is not a colour", where, 'write a colour as "#rrggbb"')
            return light
        return replace(light, colour=srgb_to_linear(value))
    if value.startswith('"'):
        diags.error("E073", "`ambient` takes a share, not a string", where, _EXAMPLES[name])
        return light
    number, unit = units.split(value)
    share = float(number) / (100.0 if unit == "%" else 1.0)
    if unit not in ("%", "") or not 0.0 <= share <= 1.0:
        diags.error("E073", f"ambient {value} is not a share between 0% and 100%", where, _EXAMPLES[name])
        return light
    return replace(light, ambient=share)


def _direction(diags: Diagnostics, texts: list[str], where: object, light: Light) -> Light:
    example = _EXAMPLES["direction"]
    if len(texts) != 3 or any(t.startswith('"') for t in texts):
        diags.error("E073", "`direction` takes three numbers X Y Z", where, example)  # type: ignore[arg-type]
        return light
    parts = [units.split(t) for t in texts]
    if any(unit for _, unit in parts):
        diags.error("E073", "`direction` takes plain numbers, without units", where, example)  # type: ignore[arg-type]
        return light
    vec = [float(n) for n, _ in parts]
    length = math.sqrt(sum(v * v for v in vec))
    if not math.isfinite(length) or length == 0.0:
        diags.error("E073", "`direction 0 0 0` points nowhere", where, example)  # type: ignore[arg-type]
        return light
    return replace(light, direction=(vec[0] / length, vec[1] / length, vec[2] / length))
