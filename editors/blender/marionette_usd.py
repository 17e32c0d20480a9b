"""Blender: import a marionette USD stage at the stage's own frame rate and in its colours
(docs/usd.md, "Blender").

Blender's USD importer takes the frame range from the stage but not the frame rate, so a 30 fps
stage plays at the scene's 24 fps. This sets the scene's rate from the stage's timeCodesPerSecond
(time code = frame number in our files, SPEC section 6). Blender 5.0's importer also gives
materials to meshes only, so the cloud's point clouds and the sticks' curves come in grey; this
gives every imported point cloud and curves object with a `displayColor` attribute and no
material the one our stages bind to them (`Looks/DisplayColor`): the attribute as the base colour.

- As an add-on (Edit > Preferences > Add-ons > Install from Disk): in the Blender application,
  whose Python has USD's `pxr`, a USD import hook sets the rate on every File > Import > USD; the
  File > Import > "Marionette USD" entry does the same without the hook.
- As a script: `blender --python editors/blender/marionette_usd.py -- scene.usda [more.usd ...]`.
- From Python (the `bpy` module): `import_stage(path)`. The `bpy` module from PyPI has no `pxr`;
  there the rate is read from a `.usda` file's layer metadata, and a crate file is refused.
"""

import re
import sys

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

bl_info = {
    "name": "Marionette USD",
    "author": "marionette_lang",
    "version": (1, 0, 0),
    "blender": (4, 2, 0),
    "location": "File > Import > Marionette USD",
    "description": "Import a USD stage at the stage's frame rate (timeCodesPerSecond), with the point clouds' "
                   "and curves' displayColor shown",
    "category": "Import-Export",
}

USD_DEFAULT_RATE = 24.0  # what USD reports when a layer authors neither rate
_RATE = re.compile(r"^\s*(timeCodesPerSecond|framesPerSecond)\s*=\s*([-+0-9.eE]+)\s*$")

try:
    from pxr import Usd
except ImportError:  # the bpy module from PyPI ships no USD Python bindings
    Usd = None


def _usda_rate(filepath: str) -> float:
    """USD's rule from a `.usda`'s layer metadata (the parenthesised block after `#usda 1.0`):
    timeCodesPerSecond, else framesPerSecond, else 24."""
    found: dict[str, float] = {}
    with open(filepath, encoding="utf-8", errors="replace") as fh:
        if not fh.readline().startswith("#usda"):
            raise ValueError(f"{filepath}: a crate file; reading its frame rate needs Blender's pxr "
                             "(the Blender application), or compile to .usda")
        for line in fh:
            if line.strip() == ")":  # the end of the layer metadata
                break
            m = _RATE.match(line)
            if m:
                found[m.group(1)] = float(m.group(2))
    return found.get("timeCodesPerSecond", found.get("framesPerSecond", USD_DEFAULT_RATE))


def stage_rate(filepath: str) -> float:
    """The stage's timeCodesPerSecond, through `pxr` when Blender has it."""
    if Usd is not None:
        return float(Usd.Stage.Open(filepath, Usd.Stage.LoadNone).GetTimeCodesPerSecond())
    return _usda_rate(filepath)


def set_scene_rate(scene: bpy.types.Scene, rate: float) -> None:
    """Blender's rate is fps / fps_base with an integer fps, so 29.97 becomes 30 / 1.001."""
    if not rate > 0:
        raise ValueError(f"frame rate {rate} is not positive")
    fps = max(1, round(rate))
    scene.render.fps = fps
    scene.render.fps_base = fps / rate


DISPLAY_COLOR = "displayColor"
ROUGHNESS = 0.8  # as the stage's UsdPreviewSurface (marionette_lang/usd/material.py)


def display_color_material() -> bpy.types.Material:
    """What the stage's `DisplayColor` material is: the `displayColor` attribute into the Principled
    BSDF's base colour, as Blender's importer builds it for a mesh."""
    mat = bpy.data.materials.new("DisplayColor")
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    bsdf = next(n for n in nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    bsdf.inputs["Roughness"].default_value = ROUGHNESS
    reader = nodes.new("ShaderNodeAttribute")
    reader.attribute_type = "GEOMETRY"
    reader.attribute_name = DISPLAY_COLOR
    mat.node_tree.links.new(reader.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def give_colours(objects: list[bpy.types.Object]) -> int:
    """The display-colour material on every point cloud and curves object that has a `displayColor`
    attribute and no material (Blender 5.0's importer assigns materials to meshes only). Returns how
    many objects got it."""
    mat = None
    count = 0
    for obj in objects:
        if obj.type not in ("POINTCLOUD", "CURVES") or DISPLAY_COLOR not in obj.data.attributes:
            continue
        if any(m is not None for m in obj.data.materials):
            continue
        mat = mat or display_color_material()
        obj.data.materials.append(mat)
        count += 1
    return count


def import_stage(filepath: str, **options: object) -> set[str]:
    """`wm.usd_import` of `filepath`, then the scene's rate from the stage and the colours."""
    before = set(bpy.context.scene.objects)
    result = bpy.ops.wm.usd_import(filepath=filepath, **options)
    if "FINISHED" in result:
        set_scene_rate(bpy.context.scene, stage_rate(filepath))
        give_colours([o for o in bpy.context.scene.objects if o not in before])
    return result


class IMPORT_SCENE_OT_marionette_usd(bpy.types.Operator, ImportHelper):
    """Import a USD stage at the stage's frame rate"""

    bl_idname = "import_scene.marionette_usd"
    bl_label = "Import Marionette USD"
    bl_options = {"REGISTER", "UNDO"}  # noqa: RUF012  (Blender reads a plain set)
    filter_glob: StringProperty(default="*.usd;*.usda;*.usdc", options={"HIDDEN"})  # type: ignore[valid-type]

    def execute(self, context: bpy.types.Context) -> set[str]:
        try:
            return import_stage(self.filepath)
        except (OSError, ValueError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}


def _menu(self: bpy.types.Menu, context: bpy.types.Context) -> None:
    self.layout.operator(IMPORT_SCENE_OT_marionette_usd.bl_idname, text="Marionette USD (.usd*)")


CLASSES: list[type] = [IMPORT_SCENE_OT_marionette_usd]

if Usd is not None:  # registering a hook without pxr makes Blender abort on the next USD import

    class MarionetteRateHook(bpy.types.USDHook):
        """Every USD import sets the scene's rate from the stage."""

        bl_idname = "marionette_rate"
        bl_label = "Marionette: frame rate from the stage"

        @staticmethod
        def on_import(import_context: object) -> bool:
            set_scene_rate(bpy.context.scene, float(import_context.get_stage().GetTimeCodesPerSecond()))
            give_colours(list(bpy.context.scene.objects))  # only those with no material yet
            return True

    CLASSES.append(MarionetteRateHook)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(_menu)


def unregister() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(_menu)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)


if __name__ == "__main__":  # blender --python marionette_usd.py -- FILE...
    for path in sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []:
        import_stage(path)
