"""Writing a scene as USD through the bulk Sdf API, atomically.

Prims are created in a fixed order (scene, then figures and cameras in source order)
because `.usda` text follows creation order; that and fixed float formatting make
the output byte-identical for identical sources.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, UsdGeom, Vt

from marionette_lang.core.ir import Camera, Figure, Scene
from marionette_lang.core.outputs import temp_prefix
from marionette_lang.runtime.fk import placement_matrix
from marionette_lang.usd.arrays import FigureArrays, figure_arrays
from marionette_lang.usd.specs import attr

METERS_PER_UNIT = 1.0
# The lens a user reads in Blender or usdview. Only aperture / focal length sets the field of view,
# but depth of field and the lens shown use the values themselves (SPEC section 6).
CAMERA_LENS_MM = 50.0
FORMATS = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc"}
_counter = itertools.count()


def gf_matrix(m: np.ndarray) -> Gf.Matrix4d:
    """USD matrices act on row vectors: transpose our column-vector matrices."""
    return Gf.Matrix4d(*(np.asarray(m, dtype=np.float64).T.ravel() + 0.0).tolist())


def matrix_array(ms: np.ndarray) -> Vt.Matrix4dArray:
    return Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(np.swapaxes(ms, -1, -2)))


def look_at(eye: tuple[float, float, float], target: tuple[float, float, float]) -> np.ndarray:
    """A camera transform (column vectors): USD cameras look down -Z with +Y up; world +Z is up."""
    e, t = np.asarray(eye, float), np.asarray(target, float)
    back = (e - t) / np.linalg.norm(e - t)
    up = np.array([0.0, 0.0, 1.0]) if abs(back[2]) < 0.999999 else np.array([0.0, 1.0, 0.0])
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(back, right), back, e
    return m


def _xform(prim: Sdf.PrimSpec, matrix: np.ndarray) -> None:
    attr(prim, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d, gf_matrix(matrix))
    attr(prim, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(["xformOp:transform"]), uniform=True)


def _figure(layer: Sdf.Layer, parent: Sdf.PrimSpec, figure: Figure, arrays: FigureArrays,
            frames: np.ndarray) -> None:
    root = Sdf.PrimSpec(parent, figure.name, Sdf.SpecifierDef, "SkelRoot")
    root.customData = {"marionette": {"class": figure.body.class_name,
                                      "species": figure.body.name if figure.body.kind == "species" else ""}}
    _xform(root, placement_matrix(figure.at, figure.facing))
    skel = Sdf.PrimSpec(root, "Skeleton", Sdf.SpecifierDef, "Skeleton")
    skel.SetInfo("apiSchemas", Sdf.TokenListOp.CreateExplicit(["SkelBindingAPI"]))
    joints = Vt.TokenArray(list(arrays.skel.paths))
    attr(skel, "joints", Sdf.ValueTypeNames.TokenArray, joints, uniform=True)
    attr(skel, "bindTransforms", Sdf.ValueTypeNames.Matrix4dArray, matrix_array(arrays.bind_world), uniform=True)
    attr(skel, "restTransforms", Sdf.ValueTypeNames.Matrix4dArray, matrix_array(arrays.rest_local), uniform=True)
    rel = Sdf.RelationshipSpec(skel, "skel:animationSource")
    motion_path = skel.path.AppendChild("Motion")
    rel.targetPathList.explicitItems = [motion_path]
    motion = Sdf.PrimSpec(skel, "Motion", Sdf.SpecifierDef, "SkelAnimation")
    attr(motion, "joints", Sdf.ValueTypeNames.TokenArray, joints, uniform=True)
    tr = attr(motion, "translations", Sdf.ValueTypeNames.Float3Array)
    ro = attr(motion, "rotations", Sdf.ValueTypeNames.QuatfArray)
    sc = attr(motion, "scales", Sdf.ValueTypeNames.Half3Array)
    times = frames.tolist()
    _samples(layer, tr.path, times, map(Vt.Vec3fArray.FromNumpy, arrays.translations))
    _samples(layer, ro.path, times, map(Vt.QuatfArray.FromNumpy, arrays.rotations))
    _samples(layer, sc.path, times, [Vt.Vec3hArray.FromNumpy(arrays.scales)] * len(times))


def _samples(layer: Sdf.Layer, path: Sdf.Path, times: list[float], values: Iterable[object]) -> None:
    """One time sample per frame. There is no bulk call for a whole time-sample map (an
    attribute spec's `timeSamples` field does not take a Python dict), so this is the
    bulk Sdf floor; the loop is kept as tight as it goes."""
    set_sample = layer.SetTimeSample
    for t, value in zip(times, values, strict=True):
        set_sample(path, t, value)


def tenths_of_unit(mm: float) -> float:
    """Millimetres in USD's unit for lens and filmback values, a tenth of a scene unit
    (UsdGeomCamera "Units"): at metersPerUnit 1 a 50 mm lens is 0.5."""
    return mm / (1000.0 * METERS_PER_UNIT / 10.0)


def _camera(layer: Sdf.Layer, parent: Sdf.PrimSpec, camera: Camera, scene: Scene) -> None:
    prim = Sdf.PrimSpec(parent, camera.name, Sdf.SpecifierDef, "Camera")
    if camera.fixed:
        _xform(prim, look_at(camera.eye, camera.target))
    else:  # aimed at, following or framing figures (issue 17): evaluated over the scene's frames
        from marionette_lang.runtime.camera import look_at_matrices, scene_camera_path

        path = scene_camera_path(scene, camera, 4.0 / 3.0)  # the aspect of the apertures below
        matrices = look_at_matrices(path.eyes, path.targets)
        _xform(prim, matrices[0])
        if camera.moves:  # an animated xformOp:transform, one sample a frame
            op = prim.attributes["xformOp:transform"].path
            times = np.arange(scene.start, scene.end + 1, dtype=np.float64).tolist()
            _samples(layer, op, times, (gf_matrix(m) for m in matrices))
    attr(prim, "projection", Sdf.ValueTypeNames.Token, "perspective", uniform=True)
    # The thesis's viewbox: clipping at NEAR and FAR, a window SIZE high at distance NEAR. USD
    # gives the field of view as aperture / focal length; the aspect is the 4:3 of the renders.
    focal = tenths_of_unit(CAMERA_LENS_MM)
    vertical = focal * camera.size / camera.near
    attr(prim, "focalLength", Sdf.ValueTypeNames.Float, focal)
    attr(prim, "verticalAperture", Sdf.ValueTypeNames.Float, vertical)
    attr(prim, "horizontalAperture", Sdf.ValueTypeNames.Float, vertical * 4.0 / 3.0)
    attr(prim, "clippingRange", Sdf.ValueTypeNames.Float2, Gf.Vec2f(camera.near, camera.far))


def build_layer(layer: Sdf.Layer, scene: Scene, arrays: list[FigureArrays], bake: bool = False) -> None:
    """The whole scene into `layer`; each figure's `Cloud` and `Sticks` follow its joints
    (each segment's prim moved by its joint's transform, or with `bake` posed at every frame:
    see `usd.geometry`)."""
    from marionette_lang.usd.geometry import Motion, figure_geometry, write_geometry

    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    with Sdf.ChangeBlock():
        root = layer.pseudoRoot
        root.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.Tokens.z)
        root.SetInfo(UsdGeom.Tokens.metersPerUnit, METERS_PER_UNIT)
        layer.timeCodesPerSecond = scene.fps
        layer.framesPerSecond = scene.fps
        layer.startTimeCode = float(scene.start)
        layer.endTimeCode = float(scene.end)
        layer.defaultPrim = scene.name
        top = Sdf.PrimSpec(layer, scene.name, Sdf.SpecifierDef, "Xform")
        for figure, figure_arr in zip(scene.figures, arrays, strict=True):
            _figure(layer, top, figure, figure_arr, frames)
            write_geometry(layer, top.nameChildren[figure.name], figure_geometry(figure, figure_arr.skel),
                           figure_arr.bind_world, Motion(figure_arr.translations, figure_arr.local_rotations,
                                                         figure_arr.world, frames.tolist()),
                           figure_arr.skel.parents, bake)
        for camera in scene.cameras:
            _camera(layer, top, camera, scene)


def scene_arrays(scene: Scene) -> list[FigureArrays]:
    frames = np.arange(scene.start, scene.end + 1, dtype=np.float64)
    return [figure_arrays(f, frames) for f in scene.figures]


def write_scene(scene: Scene, out: Path, bake: bool = False) -> None:
    """Write `scene` to `out` via a temporary file in the same folder, checked, then renamed.

    The cyclic collector is paused meanwhile, as for the front end (`compiler.collector`): the
    writer makes arrays and specs, no cycles, and with a large scene's IR alive each automatic
    collection would walk all of it again (a fifth of the writing time at 100,000 segments)."""
    from marionette_lang.compiler.collector import paused

    with paused():
        _write_scene(scene, out, bake)


def _write_scene(scene: Scene, out: Path, bake: bool) -> None:
    from marionette_lang.usd.selfcheck import check_layer

    fmt = FORMATS[out.suffix.lower()]
    arrays = scene_arrays(scene)
    tmp = out.with_name(f"{temp_prefix(out)}{next(_counter)}.tmp.{fmt}")
    try:
        layer = Sdf.Layer.CreateNew(str(tmp), args={"format": fmt})
        if layer is None:
            raise OSError(f"cannot create {tmp}")
        build_layer(layer, scene, arrays, bake)
        if not layer.Save():
            raise OSError(f"cannot write {tmp}")
        del layer
        check_layer(tmp, scene, arrays, bake=bake)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
