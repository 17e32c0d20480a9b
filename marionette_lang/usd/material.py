"""The material that shows the cloud's and the sticks' colours: `<figure>/Looks/DisplayColor`.

A `UsdPreviewSurface` whose `diffuseColor` is read from each prim's `displayColor` primvar
through a `UsdPrimvarReader_float3`, bound (MaterialBindingAPI) to the figure's `Cloud` and
`Sticks` Xforms, whose children inherit it. Without it Blender and usdview draw the prims in
their own grey, as `displayColor` alone is only a viewport hint to them.
"""

from __future__ import annotations

from pxr import Gf, Sdf, UsdShade

from marionette_lang.usd.specs import attr

T = Sdf.ValueTypeNames
ROUGHNESS = 0.8  # a matte figure: the thesis's cloud person has no highlights
FALLBACK = (0.5, 0.5, 0.5)  # the grey of a prim with no displayColor
MATERIAL = Sdf.Path("Looks/DisplayColor")  # relative to the figure


def _shader(parent: Sdf.PrimSpec, name: str, shader_id: str) -> Sdf.PrimSpec:
    prim = Sdf.PrimSpec(parent, name, Sdf.SpecifierDef, "Shader")
    attr(prim, "info:id", T.Token, shader_id, uniform=True)
    return prim


def _connect(spec: Sdf.AttributeSpec, source: Sdf.Path) -> None:
    spec.connectionPathList.explicitItems = [source]


def write_material(root: Sdf.PrimSpec) -> Sdf.Path:
    """`Looks/DisplayColor` under the figure spec `root`; returns the material's path."""
    looks = Sdf.PrimSpec(root, MATERIAL.GetParentPath().name, Sdf.SpecifierDef, "Scope")
    material = Sdf.PrimSpec(looks, MATERIAL.name, Sdf.SpecifierDef, "Material")
    surface = _shader(material, "Surface", "UsdPreviewSurface")
    reader = _shader(material, "Color", "UsdPrimvarReader_float3")
    attr(reader, "inputs:varname", T.String, "displayColor")
    attr(reader, "inputs:fallback", T.Float3, Gf.Vec3f(*FALLBACK))
    result = attr(reader, "outputs:result", T.Float3)
    _connect(attr(surface, "inputs:diffuseColor", T.Color3f), result.path)
    attr(surface, "inputs:roughness", T.Float, ROUGHNESS)
    out = attr(surface, "outputs:surface", T.Token)
    _connect(attr(material, "outputs:surface", T.Token), out.path)
    return material.path


def bind_material(prim: Sdf.PrimSpec, material: Sdf.Path) -> None:
    """`rel material:binding` to `material`, with the MaterialBindingAPI it belongs to."""
    prim.SetInfo("apiSchemas", Sdf.TokenListOp.CreateExplicit(["MaterialBindingAPI"]))
    rel = Sdf.RelationshipSpec(prim, UsdShade.Tokens.materialBinding, False)
    rel.targetPathList.explicitItems = [material]
