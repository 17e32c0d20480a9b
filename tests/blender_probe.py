"""What Blender sees in USD files, as JSON: run by `.venv-blender/bin/python` (the `bpy` module,
kept apart from usd-core), never imported by pytest. tests/test_blender.py drives it.

    blender_probe.py REQUEST.json OUT.json

REQUEST is {"addon": path of editors/blender/marionette_usd.py, "files": [{"path", "frames"}]}.
Each file is imported into an empty scene through the add-on's `import_stage`; at each frame
every armature's pose-bone heads (armature space), every point cloud's and curves object's
evaluated positions (object space) and every object's world matrix are read back, with the
cameras' lens values, the scene's rate and range, and each point cloud's and curves object's
`displayColor` attribute and materials (their nodes and links). Objects are keyed by USD prim path: the
names up the parent chain, less Blender's `.001` suffixes (a USD prim name has no dot).
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

import bpy


def _path(obj: bpy.types.Object) -> str:
    names = []
    while obj is not None:
        names.append(re.sub(r"\.\d+$", "", obj.name))
        obj = obj.parent
    return "/" + "/".join(reversed(names))


def _matrix(m: object) -> list[list[float]]:
    return [list(row) for row in m]


def _positions(ev: bpy.types.Object) -> list[float]:
    attr = ev.data.attributes["position"]
    flat = [0.0] * (3 * len(attr.data))
    attr.data.foreach_get("vector", flat)
    return flat


def _colours(data: object) -> list[float]:
    """The `displayColor` attribute's values (RGB, flat), or [] without one."""
    attr = data.attributes.get("displayColor")
    if attr is None:
        return []
    flat = [0.0] * (4 * len(attr.data))
    attr.data.foreach_get("color", flat)
    return [c for i, c in enumerate(flat) if i % 4 != 3]


def _materials(data: object) -> list[dict[str, object]]:
    """Each material's nodes (type, attribute name) and links (from node type and socket to node type
    and socket)."""
    out = []
    for mat in data.materials:
        if mat is None or mat.node_tree is None:
            out.append({"name": mat.name if mat else None, "nodes": [], "links": []})
            continue
        tree = mat.node_tree
        out.append({"name": mat.name,
                    "nodes": [[n.bl_idname, getattr(n, "attribute_name", "")] for n in tree.nodes],
                    "links": [[lk.from_node.bl_idname, getattr(lk.from_node, "attribute_name", ""),
                               lk.from_socket.name, lk.to_node.bl_idname, lk.to_socket.name]
                              for lk in tree.links]})
    return out


def _probe(addon: object, path: str, frames: list[int]) -> dict[str, object]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    start = time.perf_counter()
    result = addon.import_stage(path)
    import_ms = (time.perf_counter() - start) * 1000.0
    scene = bpy.context.scene
    objects: dict[str, dict[str, object]] = {}
    for obj in scene.objects:
        entry: dict[str, object] = {"type": obj.type, "name": obj.name, "world": []}
        if obj.type == "ARMATURE":
            entry["bones"] = [b.name for b in obj.pose.bones]
            entry["heads"] = []
        elif obj.type in ("POINTCLOUD", "CURVES"):
            entry.update(points=[], colours=_colours(obj.data), materials=_materials(obj.data))
        elif obj.type == "CAMERA":
            cam = obj.data
            entry.update(lens=cam.lens, lens_unit=cam.lens_unit, sensor_width=cam.sensor_width,
                         sensor_height=cam.sensor_height, sensor_fit=cam.sensor_fit, clip_start=cam.clip_start,
                         clip_end=cam.clip_end, angle_x=cam.angle_x, angle_y=cam.angle_y, projection=cam.type)
        objects[_path(obj)] = entry
    for frame in frames:
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for obj in scene.objects:
            entry = objects[_path(obj)]
            ev = obj.evaluated_get(depsgraph)
            entry["world"].append(_matrix(ev.matrix_world))
            if obj.type == "ARMATURE":
                entry["heads"].append([list(pb.head) for pb in ev.pose.bones])
            elif obj.type in ("POINTCLOUD", "CURVES"):
                entry["points"].append(_positions(ev))
    return {"path": path, "result": sorted(result), "import_ms": import_ms, "fps": scene.render.fps,
            "fps_base": scene.render.fps_base, "frame_start": scene.frame_start, "frame_end": scene.frame_end,
            "frames": frames, "objects": objects, "blender": bpy.app.version_string}


def load_addon(path: str) -> object:
    """editors/blender/marionette_usd.py, loaded from its file and registered (tests/blender_roundtrip.py too)."""
    spec = importlib.util.spec_from_file_location("marionette_usd", path)
    addon = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(addon)
    addon.register()
    return addon


def serve(each: Callable[[object, dict], object], request_path: str, out_path: str) -> None:
    """A Blender script's run: the request's add-on loaded, `each` file of the request answered,
    the answers written as JSON (what the test reads back)."""
    request = json.loads(Path(request_path).read_text(encoding="utf-8"))
    addon = load_addon(request["addon"])
    Path(out_path).write_text(json.dumps([each(addon, f) for f in request["files"]]), encoding="utf-8")


def main(request_path: str, out_path: str) -> None:
    serve(lambda addon, f: _probe(addon, f["path"], f["frames"]), request_path, out_path)


if __name__ == "__main__":
    main(*sys.argv[1:3])
