"""Styles in the language (issue 3): scene blocks apply to figures, figure blocks override."""

from __future__ import annotations

from pathlib import Path

import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.compiler.styles import srgb_to_linear
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import CloudStyle, Styles

SOURCE = """use std.human
scene s {
  style cloud { points 20000 seed 7 bones 30% flesh "#7a4b3a" bone "#f2f2f2" }
  figure a : human {}
  figure b : human {
    style stick { handless footless }
    style cloud { points 500 }
  }
  figure c : human { style cloud { seed 9 } }
  camera k { from 1m 2m 3m look at 0m 0m 1m  viewbox 1m 100m 2m }
}
"""


def compile_text(tmp_path: Path, text: str, **kw: object):
    src = tmp_path / "s.mar"
    src.write_text(text)
    diags = Diagnostics()
    program = compile_path(src, diags, **kw)  # type: ignore[arg-type]
    return program, diags


def test_scene_styles_apply_and_figures_override_option_by_option(tmp_path: Path) -> None:
    program, diags = compile_text(tmp_path, SOURCE)
    assert program is not None, [diags.render(d) for d in diags.items]
    a, b, c = program.scenes[0].figures
    assert a.styles.cloud.points == 20000 and a.styles.cloud.seed == 7 and a.styles.cloud.bones == 0.3
    assert a.styles.default == "cloud" and not a.styles.stick.handless
    assert b.styles.cloud.points == 500 and b.styles.cloud.seed == 7  # seed from the scene
    assert b.styles.stick.handless and b.styles.stick.footless
    assert b.styles.default == "stick"  # the figure's own first style wins
    assert c.styles.cloud.seed == 9 and c.styles.cloud.points == 20000 and c.styles.default == "cloud"


def test_no_style_means_sticks_and_the_issue_defaults(tmp_path: Path) -> None:
    program, _ = compile_text(tmp_path, "use std.human\nscene s { figure a : human {} }\n")
    assert program is not None
    assert program.scenes[0].figures[0].styles == Styles()
    assert Styles().default == "stick"


def test_colours_are_srgb_hex_converted_to_linear() -> None:
    assert srgb_to_linear('"#000000"') == (0.0, 0.0, 0.0)
    assert srgb_to_linear('"#ffffff"') == pytest.approx((1.0, 1.0, 1.0))
    assert srgb_to_linear('"#7a4b3a"') == pytest.approx(CloudStyle().flesh, abs=1e-4)
    assert srgb_to_linear('"#f2f2f2"') == pytest.approx(CloudStyle().bone, abs=1e-4)


def test_viewbox_sets_the_camera_frustum(tmp_path: Path) -> None:
    program, _ = compile_text(tmp_path, SOURCE)
    assert program is not None
    cam = program.scenes[0].cameras[0]
    assert (cam.near, cam.far, cam.size) == (1.0, 100.0, 2.0)


def test_the_point_cap_is_configurable(tmp_path: Path) -> None:
    program, diags = compile_text(tmp_path, SOURCE, max_points=1000)
    assert program is None
    assert [d.code for d in diags.errors] == ["E071"]
    assert "cap of 1000" in diags.errors[0].message


def test_usd_cameras_carry_the_viewbox(tmp_path: Path) -> None:
    import math

    from pxr import Gf, Usd, UsdGeom

    from marionette_lang.cli import main

    src = tmp_path / "s.mar"
    src.write_text(SOURCE)
    assert main(["compile", str(src)]) == 0
    stage = Usd.Stage.Open(str(tmp_path / "s.usda"))
    cam = UsdGeom.Camera(stage.GetPrimAtPath("/s/k")).GetCamera(Usd.TimeCode.Default())
    assert cam.GetFieldOfView(Gf.Camera.FOVVertical) == pytest.approx(math.degrees(2 * math.atan(2 / 2 / 1)))
    assert (cam.clippingRange.min, cam.clippingRange.max) == (1.0, 100.0)
