"""Drawing styles (issue 3): `style cloud { ... }` and `style stick { ... }`.

Colours are `"#rrggbb"` strings (sRGB), kept as linear RGB: the cloud's `flesh` and `bone`, the
sticks' `colour` (also spelt `color`; without it the sticks take the cloud's `bone`).

A scene's style blocks apply to all its figures; a figure's own blocks override them
option by option. The first style a figure (or else its scene) names is the one drawn
by default; with none named it is `stick`. USD always carries both.
"""

from __future__ import annotations

import os
import re
from dataclasses import replace

from lark import Tree

from marionette_lang.compiler import units
from marionette_lang.compiler.syntax import span
from marionette_lang.core.diagnostics import Diagnostics, Span
from marionette_lang.core.ir import CloudStyle, StickStyle, Styles, Vec3
from marionette_lang.core.names import did_you_mean

DEFAULT_MAX_POINTS = 5_000_000
KINDS = ("cloud", "stick", "axes")  # axes (issue 17): each segment's frame; it has no options yet
VALUED = {"cloud": ("points", "seed", "bones", "flesh", "bone"), "stick": ("colour",), "axes": ()}
FLAGS = {"cloud": (), "stick": ("handless", "footless"), "axes": ()}
SPELLINGS = {"color": "colour"}  # another spelling of an option, read as the option
HEX = re.compile(r'"#([0-9a-fA-F]{6})"')


def max_points_from_env() -> int:
    value = os.environ.get("MARIONETTE_MAX_POINTS", "")
    return int(value) if value.isdigit() else DEFAULT_MAX_POINTS


def srgb_to_linear(text: str) -> Vec3:
    """`"#rrggbb"` (sRGB, as colour pickers give it) -> linear RGB, which USD's displayColor is."""
    match = HEX.fullmatch(text)
    assert match is not None
    out = []
    for i in range(3):
        c = int(match.group(1)[2 * i: 2 * i + 2], 16) / 255.0
        out.append(c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4)
    return (out[0], out[1], out[2])


class StyleReader:
    def __init__(self, diags: Diagnostics, max_points: int | None = None):
        self.diags = diags
        self.max_points = max_points if max_points is not None else max_points_from_env()
        self.over_cap = False  # a figure's `points` was refused (E071): a scene's total would repeat it

    def read(self, path: str, blocks: list[Tree], base: Styles) -> Styles:
        """Apply `blocks` (style trees, in source order) over `base`."""
        cloud, stick = base.cloud, base.stick
        first: str | None = None
        for block in blocks:
            kind_tok = block.children[0]
            kind = str(kind_tok)
            if kind not in KINDS:
                self.diags.error("E072", f"unknown style `{kind}`", span(path, kind_tok),
                                 did_you_mean(kind, KINDS) or "styles: cloud, stick, axes")
                continue
            first = first or kind
            for opt in block.children[1:]:
                if kind == "cloud":
                    cloud = self._cloud_option(path, opt, cloud)
                elif kind == "stick":
                    stick = self._stick_option(path, opt, stick)
                else:
                    self._option(path, opt, kind)  # every option of `axes` is unknown (E072)
        return replace(base, cloud=cloud, stick=stick, default=first or base.default)

    def _option(self, path: str, opt: Tree, kind: str) -> tuple[str, str | None, Span] | None:
        name_tok = opt.children[0]
        name = SPELLINGS.get(str(name_tok), str(name_tok))
        value = str(opt.children[1]) if len(opt.children) > 1 else None
        where = span(path, opt)
        known = VALUED[kind] + FLAGS[kind]
        if name not in known:
            self.diags.error("E072", f"unknown option `{name}` of style {kind}", span(path, name_tok),
                             did_you_mean(name, known) or f"options of style {kind}: " + ", ".join(known))
            return None
        if name in FLAGS[kind] and value is not None:
            self.diags.error("E073", f"`{name}` takes no value", where, f"write just `{name}`")
            return None
        if name in VALUED[kind] and value is None:
            self.diags.error("E073", f"`{name}` needs a value", where, _EXAMPLES.get(name))
            return None
        return name, value, where

    def _cloud_option(self, path: str, opt: Tree, cloud: CloudStyle) -> CloudStyle:
        got = self._option(path, opt, "cloud")
        if got is None:
            return cloud
        name, value, where = got
        assert value is not None
        if name in ("flesh", "bone"):
            colour = self._colour(value, where)
            return cloud if colour is None else replace(cloud, **{name: colour})
        if value.startswith('"'):
            self.diags.error("E073", f"`{name}` takes a number, not a string", where, _EXAMPLES[name])
            return cloud
        if name == "bones":
            number, unit = units.split(value)
            if unit not in ("%", ""):
                self.diags.error("E021", f"`{value}` is not a share", where, "write a percentage such as `30%`")
                return cloud
            share = float(number) / (100.0 if unit == "%" else 1.0)
            if not 0.0 <= share <= 1.0:
                self.diags.error("E074", f"bones {value} is not between 0% and 100%", where, _EXAMPLES[name])
                return cloud
            return replace(cloud, bones=share)
        count = units.quantity(value, where, units.COUNT, self.diags)
        if count is None:
            return cloud
        if count < 0:
            self.diags.error("E070", f"`{name}` cannot be negative ({value})", where, _EXAMPLES[name])
            return cloud
        if name == "points" and count > self.max_points:
            self.over_cap = True
            self.diags.error("E071", f"points {value} is over the cap of {self.max_points} points per figure",
                             where, "lower `points`, or raise the cap with --max-points N "
                             "(or MARIONETTE_MAX_POINTS)")
            return cloud
        if name == "seed" and count >= 2**63:
            self.diags.error("E070", f"seed {value} is too large", where, "a seed lies in 0..2^63-1")
            return cloud
        return replace(cloud, **{name: int(count)})

    def _colour(self, value: str, where: Span) -> Vec3 | None:
        """A `"#rrggbb"` value as linear RGB; E073 for anything else."""
        if not HEX.fullmatch(value):
            self.diags.error("E073", f"`{value}` is not a colour", where, 'write a colour as "#rrggbb"')
            return None
        return srgb_to_linear(value)

    def _stick_option(self, path: str, opt: Tree, stick: StickStyle) -> StickStyle:
        got = self._option(path, opt, "stick")
        if got is None:
            return stick
        name, value, where = got
        if name == "colour":
            assert value is not None
            colour = self._colour(value, where)
            return stick if colour is None else replace(stick, colour=colour)
        return replace(stick, **{name: True})


_EXAMPLES = {"points": "for example `points 20000`", "seed": "for example `seed 7`",
             "bones": "for example `bones 30%`", "flesh": 'for example `flesh "#7a4b3a"`',
             "bone": 'for example `bone "#f2f2f2"`', "colour": 'for example `colour "#3a5f8a"`'}
