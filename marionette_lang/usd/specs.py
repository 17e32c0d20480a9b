"""Authoring one attribute spec through the bulk Sdf API, for the writer and the geometry alike."""

from __future__ import annotations

from pxr import Sdf, UsdGeom


def attr(prim: Sdf.PrimSpec, name: str, type_name: Sdf.ValueTypeName, value: object = None, uniform: bool = False,
         interpolation: str | None = None, element_size: int | None = None) -> Sdf.AttributeSpec:
    """A new attribute on `prim`, with its default `value` and its primvar metadata when given."""
    spec = Sdf.AttributeSpec(prim, name, type_name, Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    if value is not None:
        spec.default = value
    if interpolation is not None:
        spec.SetInfo(UsdGeom.Tokens.interpolation, interpolation)
    if element_size is not None:
        spec.SetInfo(UsdGeom.Tokens.elementSize, element_size)
    return spec
