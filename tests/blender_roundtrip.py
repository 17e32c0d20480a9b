"""Blender's half of the USD round trip: run by `.venv-blender/bin/python` (the `bpy` module, kept
apart from usd-core), never imported by pytest. tests/test_import_usd.py drives it.

    blender_roundtrip.py REQUEST.json OUT.json

REQUEST is {"addon": path of editors/blender/marionette_usd.py, "files": [{"path", "export"}]}.
Each stage is imported into an empty scene through the add-on's `import_stage` (which sets the
scene's rate from the stage; Blender sets the frame range from it), then written back with
`wm.usd_export`: armatures and their animation only, over the scene's frame range. OUT lists, per
file, the export's path, the scene's range and rate, and the seconds each step took.
"""

from __future__ import annotations

import sys
import time

import bpy
from blender_probe import serve


def _round_trip(addon: object, path: str, export: str) -> dict[str, object]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    start = time.perf_counter()
    result = addon.import_stage(path)
    imported = time.perf_counter() - start
    scene = bpy.context.scene
    start = time.perf_counter()
    done = bpy.ops.wm.usd_export(filepath=export, selected_objects_only=False, export_animation=True,
                                 export_armatures=True, export_meshes=False, export_cameras=False,
                                 export_lights=False, export_materials=False, export_shapekeys=False,
                                 export_hair=False, export_curves=False, export_points=False)
    exported = time.perf_counter() - start
    return {"path": path, "export": export, "import": sorted(result), "export_result": sorted(done),
            "frame_start": scene.frame_start, "frame_end": scene.frame_end,
            "fps": scene.render.fps / scene.render.fps_base, "import_s": imported, "export_s": exported,
            "armatures": sorted(o.name for o in scene.objects if o.type == "ARMATURE"),
            "blender": bpy.app.version_string}


def main(request_path: str, out_path: str) -> None:
    serve(lambda addon, f: _round_trip(addon, f["path"], f["export"]), request_path, out_path)


if __name__ == "__main__":
    main(*sys.argv[1:3])
