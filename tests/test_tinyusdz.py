"""TinyUSDZ against pxr on the same files (SPEC section 6: the output is judged by what consumers see).

TinyUSDZ is the `tinyusdz` package pinned in pyproject's `test` extra: its own USD parser (no
libusd, so it sits beside usd-core in `.venv`) and its Tydra scene converter. Every example and
the synthetic scene of tests/test_usd_readback.py are compiled to `.usda` and read by both.

What TinyUSDZ 0.9.4's Python binding gives, and so what is compared (docs/usd.md, "TinyUSDZ"):

- the Skeleton's `joints`, `bindTransforms` and `restTransforms` (`Prim.get_attribute`), and
  Tydra's skeleton (its parent indices, bind and rest transforms);
- the animation: Tydra's skeletal channels (translation, rotation, scale samplers per joint) and
  the SkelAnimation's raw time samples;
- the cloud's prims: each Points sits in its joint's Xform, nested as the joints are. Tydra
  turns each Xform's time-sampled xform ops into a node animation (translation and rotation
  samplers, at the frames written: a still value is held, docs/usd.md) and gives the others a
  local matrix, under a node whose global matrix places the figure. The
  binding exposes no attribute of a Points or BasisCurves prim (`property_names` fails,
  `get_attribute` gives None) and Tydra converts only meshes, so the points are read from
  TinyUSDZ's own serialisation of the parsed prim (`Prim.to_string`), then posed by TinyUSDZ's
  transforms at every frame and compared with pxr's posed points;
- the sticks: their points' time samples, from the same serialisation, placed by the node of
  `Sticks` (it has no animation of its own), at every frame.
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import tinyusdz
from pxr import Usd, UsdGeom, UsdSkel
from test_usd_readback import compile_example

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.mar"))
SOURCES = [p.stem for p in EXAMPLES] + ["synthetic"]
TOL = 1e-5  # metres (and unit quaternions, matrices): the acceptance line; TinyUSDZ samples in float32
PIN = "0.9.4"

assert EXAMPLES, "no examples/*.mar found"


@dataclass
class File:
    pxr: Usd.Stage
    tiny: tinyusdz.Stage
    scene: tinyusdz.RenderScene

    def figures(self) -> list[Usd.Prim]:
        return [p for p in self.pxr.GetDefaultPrim().GetChildren() if p.IsA(UsdSkel.Root)]

    def animations(self) -> dict[str, tinyusdz.RenderAnimation]:
        return {a.abs_path: a for a in self.scene.animations()}

    def nodes(self) -> dict[str, tinyusdz.RenderNode]:
        out: dict[str, tinyusdz.RenderNode] = {}
        todo = list(self.scene.nodes())
        while todo:
            node = todo.pop()
            out[node.abs_path] = node
            todo.extend(node.children())
        return out




@pytest.fixture(scope="module", params=SOURCES)
def file(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> File:
    usd = compile_example(request.param, tmp_path_factory.mktemp(request.param))
    tiny = tinyusdz.load(str(usd))
    return File(Usd.Stage.Open(str(usd)), tiny, tinyusdz.tydra.convert_to_render_scene(tiny))


def test_tinyusdz_is_the_pinned_one() -> None:
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert f'"tinyusdz=={PIN}"' in text, "pyproject's test extra pins tinyusdz"
    assert tinyusdz.__version__ == PIN


def _sampler(anim: tinyusdz.RenderAnimation, channel: dict) -> tuple[np.ndarray, np.ndarray]:
    sampler = anim.samplers()[channel["sampler"]]
    assert sampler.interpolation == "linear"
    return np.asarray(sampler.times, dtype=np.float64), np.asarray(sampler.values, dtype=np.float64)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    """(F, 4) quaternions x y z w -> (F, 3, 3) rotations acting on row vectors, as USD writes them."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    m = np.empty((len(q), 3, 3))
    m[:, 0] = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)], 1)
    m[:, 1] = np.stack([2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)], 1)
    m[:, 2] = np.stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)], 1)
    return m


# ------------------------------------------------------------------------------------------------
# Joints: the skeleton and its animation
# ------------------------------------------------------------------------------------------------

def test_skeleton_joints_rest_and_bind_match(file: File) -> None:
    skeletons = {s.abs_path: s for s in file.scene.skeletons()}
    for fig in file.figures():
        path = f"{fig.GetPath()}/Skeleton"
        skel = UsdSkel.Skeleton(file.pxr.GetPrimAtPath(path))
        joints = [str(j) for j in skel.GetJointsAttr().Get()]
        prim = file.tiny.get_prim_at_path(path)
        assert prim is not None and prim.type_name == "Skeleton"
        assert ast.literal_eval(prim.get_attribute("joints").value.to_string()) == joints
        tydra = skeletons[path]
        assert tydra.num_joints == len(joints)
        parents = list(UsdSkel.Topology(skel.GetJointsAttr().Get()).GetParentIndices())
        assert np.asarray(tydra.parent_joint_indices).tolist() == parents
        for name, got in (("bindTransforms", tydra.bind_transforms), ("restTransforms", tydra.rest_transforms)):
            want = np.array(skel.GetPrim().GetAttribute(name).Get(), dtype=np.float64).reshape(-1, 16)
            raw = np.asarray(prim.get_attribute(name).value, dtype=np.float64)
            assert np.abs(raw - want).max() < 1e-12, f"{path}.{name} as parsed"
            assert np.abs(np.asarray(got, dtype=np.float64) - want).max() < 1e-12, f"{path}.{name} in Tydra"


def test_animation_samples_match(file: File) -> None:
    """Tydra's skeletal channels: one sampler a joint for each of translation, rotation and scale,
    sampled at every frame, equal to pxr's SkelAnimation values there."""
    anims = file.animations()
    frames = np.arange(file.pxr.GetStartTimeCode(), file.pxr.GetEndTimeCode() + 1)
    for fig in file.figures():
        path = f"{fig.GetPath()}/Skeleton/Motion"
        motion = UsdSkel.Animation(file.pxr.GetPrimAtPath(path))
        anim = anims[path]
        assert anim.has_skeletal
        want = {"translation": np.array([motion.GetTranslationsAttr().Get(t) for t in frames], dtype=np.float64),
                "rotation": np.array([[[*q.GetImaginary(), q.GetReal()] for q in motion.GetRotationsAttr().Get(t)]
                                      for t in frames], dtype=np.float64),
                "scale": np.array([motion.GetScalesAttr().Get(t) for t in frames], dtype=np.float64)}
        joints = want["translation"].shape[1]
        seen = set()
        for channel in anim.channels():
            assert channel["target_type"] == "skeleton_joint"
            j, kind = channel["joint_id"], channel["path"]
            times, values = _sampler(anim, channel)
            assert np.array_equal(times, frames), f"{path} {kind} of joint {j}: sampled at other times"
            err = np.abs(values.reshape(len(frames), -1) - want[kind][:, j]).max()
            assert err < TOL, f"{path} {kind} of joint {j}: TinyUSDZ is {err:.2e} from pxr"
            seen.add((j, kind))
        assert seen == {(j, k) for j in range(joints) for k in want}, "a channel for every joint and part"
        raw = file.tiny.get_prim_at_path(path).get_attribute_timesamples("translations")
        assert [t for t, _ in raw] == frames.tolist()
        assert np.abs(np.array([np.asarray(v) for _, v in raw], dtype=np.float64) - want["translation"]).max() < 1e-7


# ------------------------------------------------------------------------------------------------
# Points: each cloud prim posed by TinyUSDZ's transforms, and the sticks' samples
# ------------------------------------------------------------------------------------------------

_POINTS = re.compile(r"point3f\[\] points = (\[[^\]]*\])")


def _parsed_points(prim: tinyusdz.Prim) -> np.ndarray:
    """The prim's `points` as TinyUSDZ parsed them, from its serialisation of the prim (the
    binding's attribute access does not cover Points and BasisCurves)."""
    found = _POINTS.search(prim.to_string())
    assert found, f"{prim.name}: TinyUSDZ shows no points"
    return np.array(ast.literal_eval(found.group(1)), dtype=np.float64).reshape(-1, 3)


def _parsed_samples(prim: tinyusdz.Prim) -> dict[float, np.ndarray]:
    """The prim's `points` time samples as TinyUSDZ parsed them, from its serialisation."""
    text = prim.to_string()
    start = text.index("point3f[] points.timeSamples = {")
    body = text[text.index("{", start) + 1:text.index("\n    }", start)]
    out = {}
    for line in body.strip().splitlines():
        time, values = line.strip().rstrip(",").split(":", 1)
        out[float(time)] = np.array(ast.literal_eval(values.strip()), dtype=np.float64).reshape(-1, 3)
    return out


def test_stick_points_match(file: File) -> None:
    nodes = file.nodes()
    frames = np.arange(file.pxr.GetStartTimeCode(), file.pxr.GetEndTimeCode() + 1)
    checked = 0
    for fig in file.figures():
        sticks = UsdGeom.BasisCurves(fig.GetChild("Sticks"))
        if not sticks.GetPointsAttr().GetTimeSamples():
            continue  # no sticks
        place = np.array(nodes[str(fig.GetChild("Sticks").GetPath())].global_matrix, dtype=np.float64)
        samples = _parsed_samples(file.tiny.get_prim_at_path(str(fig.GetChild("Sticks").GetPath())))
        assert sorted(samples) == frames.tolist()
        for frame in frames:
            time = Usd.TimeCode(frame)
            m = np.array(sticks.ComputeLocalToWorldTransform(time))
            want = np.array(sticks.GetPointsAttr().Get(time), dtype=np.float64) @ m[:3, :3] + m[3, :3]
            got = samples[frame] @ place[:3, :3] + place[3, :3]
            err = float(np.abs(got - want).max())
            assert err < TOL, f"{fig.GetPath()}/Sticks frame {frame}: TinyUSDZ puts an end {err:.2e} m from pxr"
            checked += len(want)
    assert checked > 0, "no stick points"


def _held(times: np.ndarray, values: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """A linear sampler's values at every frame. The cloud's xform ops are held (docs/usd.md):
    samples at whole frames, and across a gap the two samples are equal, so linear
    interpolation there gives that value; asserted here, then the value is taken."""
    at = np.searchsorted(times, frames, side="right") - 1
    gaps = np.flatnonzero(np.diff(times) > 1)
    assert np.array_equal(values[gaps], values[gaps + 1]), "a gap between two unequal samples"
    assert times[0] == frames[0] and times[-1] == frames[-1]
    return values[at]


def _local(node: tinyusdz.RenderNode, anim: tinyusdz.RenderAnimation | None, frames: np.ndarray) -> np.ndarray:
    """(F, 4, 4) a node's local transform (row vectors) at every frame: its node animation's
    translation and rotation where it has them, else its local matrix."""
    local = np.repeat(np.array(node.local_matrix, dtype=np.float64)[None], len(frames), axis=0)
    if anim is None:
        return local
    channels = {c["path"]: c for c in anim.channels()}
    assert set(channels) <= {"rotation", "translation"} and anim.has_node
    if "rotation" in channels:
        times, q = _sampler(anim, channels["rotation"])
        local[:, :3, :3] = _quat_matrix(_held(times, q.reshape(-1, 4), frames))
    if "translation" in channels:
        times, t = _sampler(anim, channels["translation"])
        local[:, 3, :3] = _held(times, t.reshape(-1, 3), frames)
    return local


def test_cloud_points_match(file: File) -> None:
    """Each cloud Points sits in its joint's Xform, nested as the joints are: TinyUSDZ's node
    transforms, composed down the tree from `Cloud`'s global matrix, pose its parsed points
    where pxr puts them at every frame."""
    anims, nodes = file.animations(), file.nodes()
    frames = np.arange(file.pxr.GetStartTimeCode(), file.pxr.GetEndTimeCode() + 1)
    checked = worst = 0.0
    for fig in file.figures():
        cloud = fig.GetChild("Cloud")
        top = np.array(nodes[str(cloud.GetPath())].global_matrix, dtype=np.float64)  # row vectors
        world = {str(cloud.GetPath()): np.repeat(top[None], len(frames), axis=0)}
        for prim in Usd.PrimRange(cloud):
            path = str(prim.GetPath())
            if prim == cloud:
                continue
            world[path] = _local(nodes[path], anims.get(path), frames) @ world[str(prim.GetParent().GetPath())]
            if not prim.IsA(UsdGeom.Points):
                continue
            local = _parsed_points(file.tiny.get_prim_at_path(path))
            posed = np.einsum("nj,fjk->fnk", local, world[path][:, :3, :3]) + world[path][:, None, 3, :3]
            geom = UsdGeom.PointBased(prim)
            for i, frame in enumerate(frames):
                time = Usd.TimeCode(frame)
                m = np.array(geom.ComputeLocalToWorldTransform(time))
                want = np.array(geom.GetPointsAttr().Get(time), dtype=np.float64) @ m[:3, :3] + m[3, :3]
                err = float(np.abs(posed[i] - want).max())
                assert err < TOL, f"{path} frame {frame}: TinyUSDZ puts a point {err:.2e} m from pxr"
                worst = max(worst, err)
            checked += len(local) * len(frames)
    assert checked > 0, "no cloud points"
    print(f"{int(checked)} posed points, max error {worst:.2e} m")
