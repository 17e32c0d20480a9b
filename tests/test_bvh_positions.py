"""BVH position channels, text encodings and line endings, read as Blender and bvhio read them.

The reference is bvhio's parse (each position channel replaces its axis of the OFFSET; rotations
are the listed channels composed in order, as Blender's importer reads them), with forward
kinematics done here: world = parent world x T(position) x R. The figure's positions are pxr's
UsdSkel evaluation of the compiled import, compared at every joint, End Site and frame.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from test_bvh import UP, import_compile, segment_names, usd_points

from marionette_lang.cli import main
from marionette_lang.core.take import load_take

with warnings.catch_warnings():  # PyGLM, under bvhio, warns that `import glm` will be deprecated
    warnings.simplefilter("ignore", PendingDeprecationWarning)
    import bvhio

TOL = 1e-4  # of the figure's height


def _matrix(q: object) -> np.ndarray:
    w, x, y, z = q.w, q.x, q.y, q.z  # type: ignore[attr-defined]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def bvhio_points(path: Path, unit: float = 0.01, up: str = "y") -> dict[str, np.ndarray]:
    """Joint name (or `name/end`) -> (F, 3) world metres, from bvhio's keyframes."""
    out: dict[str, np.ndarray] = {}

    def visit(joint: bvhio.BvhJoint, parents: list[np.ndarray] | None) -> None:
        worlds = []
        for f, key in enumerate(joint.Keyframes):
            local = np.eye(4)
            local[:3, :3] = _matrix(key.Rotation)
            local[:3, 3] = tuple(key.Position)
            worlds.append(local if parents is None else parents[f] @ local)
        out[joint.Name] = np.array([w[:3, 3] for w in worlds])
        if not joint.Children:  # bvhio gives every joint an EndSite; these files give one to each leaf
            out[f"{joint.Name}/end"] = np.array([(w @ np.append(tuple(joint.EndSite), 1.0))[:3] for w in worlds])
        for child in joint.Children:
            visit(child, worlds)

    visit(bvhio.readAsBvh(str(path)).Root, None)
    return {k: v @ UP[up].T * unit for k, v in out.items()}


def worst(ref: dict[str, np.ndarray], got: dict[str, np.ndarray], names: list[str]) -> float:
    """The largest error over joints, End Sites and frames, as a fraction of the figure's height."""
    seg = segment_names(names)
    z = np.concatenate([v[:, 2] for v in ref.values()])
    height = float(z.max() - z.min())
    errors = [np.abs(got[seg[k.partition("/")[0]] + ("_end" if "/" in k else "")] - v).max() for k, v in ref.items()]
    return float(max(errors)) / height


SIX = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"


def bvh_text(tree: list[tuple[int, str, tuple[float, float, float], bool, tuple[float, float, float] | None]],
             rows: np.ndarray, frame_time: float = 1 / 30) -> str:
    """(depth, name, OFFSET, six channels (else three rotations), End Site) in file order, then the motion."""
    lines = ["HIERARCHY"]
    depth_open: list[int] = []
    for depth, name, offset, six, end in tree:
        while depth_open and depth_open[-1] >= depth:
            lines.append("  " * depth_open.pop() + "}")
        pad = "  " * depth
        lines += [f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {name}", pad + "{",
                  f"{pad}  OFFSET {offset[0]} {offset[1]} {offset[2]}",
                  pad + "  " + (SIX if six else "CHANNELS 3 Zrotation Xrotation Yrotation")]
        if end is not None:
            lines += [f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {end[0]} {end[1]} {end[2]}", pad + "  }"]
        depth_open.append(depth)
    while depth_open:
        lines.append("  " * depth_open.pop() + "}")
    lines += ["MOTION", f"Frames: {len(rows)}", f"Frame Time: {frame_time:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def _angles(rng: np.random.Generator, frames: int, joints: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, frames)[:, None]
    return 40 * np.sin(t * rng.uniform(0.5, 2, (1, 3 * joints)) + rng.uniform(0, 6, (1, 3 * joints)))


def nonzero_root_offset(path: Path) -> list[str]:
    """A root at OFFSET (10, 90, -5) whose channels say where it is, and a joint whose constant position
    channels differ from its OFFSET (the channels win)."""
    tree = [(0, "Hips", (10.0, 90.0, -5.0), True, None), (1, "Spine", (0.0, 10.0, 0.0), False, None),
            (2, "Head", (0.0, 30.0, 0.0), True, (0.0, 15.0, 0.0)), (1, "Leg", (8.0, -5.0, 0.0), False, None),
            (2, "Shin", (0.0, -40.0, 0.0), False, (0.0, -40.0, 5.0))]
    rng = np.random.default_rng(5)
    frames = 40
    rot = _angles(rng, frames, 5)
    cols = [np.stack([np.linspace(0, 50, frames), 95 + 3 * np.sin(np.arange(frames)), np.full(frames, 7.0)], 1),
            rot[:, 0:3], rot[:, 3:6], np.tile([1.0, 25.0, 2.0], (frames, 1)), rot[:, 6:9], rot[:, 9:12], rot[:, 12:15]]
    path.write_text(bvh_text(tree, np.concatenate(cols, axis=1)))
    return [t[1] for t in tree]


def ground_projected(path: Path, frames: int = 60) -> list[str]:
    """As a published dataset writes it: six channels on every joint, a root on the ground (heading only)
    above the hips, whose own position channels move; the others' hold their offsets."""
    tree = [(0, "joint_Root", (0.0, 0.0, 0.0), True, None), (1, "Hips", (0.0, 95.0, 0.0), True, None),
            (2, "Spine", (0.0, 12.0, -1.0), True, None), (3, "Head", (0.0, 40.0, 0.0), True, (0.0, 18.0, 0.0)),
            (2, "LeftLeg", (9.0, -4.0, 0.0), True, None), (3, "LeftShin", (0.0, -42.0, 0.0), True, (0.0, -40.0, 6.0)),
            (2, "RightLeg", (-9.0, -4.0, 0.0), True, (0.0, -80.0, 5.0))]
    rng = np.random.default_rng(11)
    t = np.arange(frames) / 30
    rot = _angles(rng, frames, 7)
    root_pos = np.stack([120 * np.sin(t), np.zeros(frames), 80 * t], 1)
    root_rot = np.stack([np.zeros(frames), np.zeros(frames), 60 * t], 1)  # Z X Y: only a heading, about Y (up)
    hips_pos = np.stack([4 * np.sin(5 * t), 95 + 6 * np.sin(7 * t), 3 * np.cos(4 * t)], 1)
    cols = [root_pos, root_rot, hips_pos, rot[:, 3:6]]
    for _, _, offset, _, _ in tree[2:]:
        cols += [np.tile(offset, (frames, 1)), rot[:, :3] * 0.5]
        rot = np.roll(rot, 3, axis=1)
    path.write_text(bvh_text(tree, np.concatenate(cols, axis=1)))
    return [t[1] for t in tree]


CASES = [pytest.param(nonzero_root_offset, id="root-offset"), pytest.param(ground_projected, id="ground-projected")]


@pytest.mark.parametrize("make", CASES)
def test_positions_match_blender_style_fk(tmp_path: Path, make) -> None:  # type: ignore[no-untyped-def]
    src = tmp_path / "in.bvh"
    names = make(src)
    _, usd = import_compile(tmp_path, src, "fig")
    ref = bvhio_points(src)
    assert len(ref) > len(names)  # every joint and End Site is compared
    assert worst(ref, usd_points(usd, "/fig/fig"), names) <= TOL


def test_the_moving_hips_carry_the_root_motion(tmp_path: Path) -> None:
    src = tmp_path / "in.bvh"
    ground_projected(src)
    import_compile(tmp_path, src, "fig")
    take = load_take(tmp_path / "fig.npz")
    assert take.root_at is not None
    np.testing.assert_allclose(take.root_at, bvhio_points(src)["Hips"], atol=1e-9)
    text = (tmp_path / "fig.mar").read_text()
    assert "segment hips parent root " in text and "segment joint_root parent hips_to_joint_root_2 " in text


def test_ground_projected_export_reimports_to_the_same_positions(tmp_path: Path) -> None:
    src = tmp_path / "in.bvh"
    names = ground_projected(src, 20)
    mar, usd = import_compile(tmp_path, src, "fig")
    back = tmp_path / "back.bvh"
    assert main(["export", "bvh", str(mar), "-o", str(back)]) == 0
    _, usd2 = import_compile(tmp_path, back, "again")
    first, second = usd_points(usd, "/fig/fig"), usd_points(usd2, "/again/again")
    assert set(first) == set(second)
    ref = bvhio_points(src)
    assert worst(ref, second, names) <= TOL


def test_two_moving_joints_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "in.bvh"
    ground_projected(src, 5)
    lines = src.read_text().splitlines()
    motion = lines.index("MOTION") + 3
    for k in range(motion + 1, len(lines)):  # Spine's Xposition (column 12) moves from the second frame on
        values = lines[k].split()
        values[12] = f"{float(values[12]) + k:.6f}"
        lines[k] = " ".join(values)
    src.write_text("\n".join(lines) + "\n")
    assert main(["import", "bvh", str(src), "-o", str(tmp_path / "out.mar")]) == 1
    err = capsys.readouterr().err
    assert "error[E104]: joint `Spine` moves along its Xposition channel (frame 1" in err and "hint:" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.bvh"]


UNICODE = ["腰", "左腕", "右腕", "Épaule", "Hüfte"]


def _unicode_bvh() -> str:
    tree = [(0, UNICODE[0], (0.0, 0.0, 0.0), True, None), (1, UNICODE[1], (10.0, 0.0, 0.0), False, (10.0, 0.0, 0.0)),
            (1, UNICODE[2], (-10.0, 0.0, 0.0), False, None), (2, UNICODE[3], (0.0, 5.0, 0.0), False, None),
            (3, UNICODE[4], (0.0, 5.0, 0.0), False, (0.0, 5.0, 0.0))]
    return bvh_text(tree, _angles(np.random.default_rng(2), 3, 6))


@pytest.mark.parametrize("encoding", ["utf-8", "utf-8-sig"])
def test_utf8_names_keep_their_letters(tmp_path: Path, encoding: str) -> None:
    src = tmp_path / "in.bvh"
    src.write_bytes(_unicode_bvh().encode(encoding))
    mar, _ = import_compile(tmp_path, src, "fig")
    names = load_take(tmp_path / "fig.npz").names
    assert [n for n in names if "_to_" not in n] == ["root", "yao", "zuowan", "youwan", "epaule", "hufte"]
    text = mar.read_text(encoding="utf-8")
    for raw in UNICODE:
        assert f"  # {raw}\n" in text  # the original name, not mojibake


def test_latin1_text_is_read_when_it_is_not_utf8(tmp_path: Path) -> None:
    text = _unicode_bvh()
    for k, raw in enumerate(UNICODE[:3]):
        text = text.replace(f" {raw}\n", f" joint{k}\n")
    src = tmp_path / "in.bvh"
    src.write_bytes(text.encode("latin-1"))
    mar, _ = import_compile(tmp_path, src, "fig")
    assert load_take(tmp_path / "fig.npz").names[-2:] == ("epaule", "hufte")
    assert "  # Hüfte\n" in mar.read_text(encoding="utf-8")


def test_cr_only_line_endings(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lf = tmp_path / "lf.bvh"
    nonzero_root_offset(lf)
    cr = tmp_path / "cr.bvh"
    cr.write_bytes(lf.read_bytes().replace(b"\n", b"\r"))
    import_compile(tmp_path, lf, "a")
    import_compile(tmp_path, cr, "b")
    a, b = load_take(tmp_path / "a.npz"), load_take(tmp_path / "b.npz")
    assert a.names == b.names and a.angles is not None and b.angles is not None
    np.testing.assert_array_equal(a.angles, b.angles)
    capsys.readouterr()
    bad = tmp_path / "bad.bvh"  # an error in such a file still names its line
    bad.write_bytes(cr.read_bytes().replace(b"OFFSET 0.0 30.0 0.0", b"OFFSET 0.0 thirty 0.0"))
    assert main(["import", "bvh", str(bad), "-o", str(tmp_path / "c.mar")]) == 1
    err = capsys.readouterr().err
    assert f"{bad}:12:18: error[E102]: the OFFSET of `Head` should be a number, not `thirty`" in err, err
