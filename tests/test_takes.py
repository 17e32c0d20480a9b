"""Takes (issue 4): the file format, and `take "FILE"` in a figure, typed by class like scripts."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdSkel

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.core.ir import Body, Samples
from marionette_lang.core.take import MAX_SAMPLES, Take, TakeError, load_take, save_take
from marionette_lang.runtime.curves import hold_limits
from marionette_lang.runtime.inbetween import sample_figure

SCENE = """use std.human
class spider {{ segment leg parent root length 10cm }}
scene s {{
  fps {fps}
  {frames}
  figure bob : female_50 {{ take "{take}"{start} }}
}}
"""


def human(tmp_path: Path) -> Body:
    src = tmp_path / "body.mar"
    src.write_text("use std.human\nscene b { frames 0..0; figure f : female_50 {} }\n")
    program = compile_path(src, Diagnostics())
    assert program is not None
    return program.scene("b").figures[0].body


def angle_take(body: Body, frames: int, fps: float = 30.0, class_name: str = "human", seed: int = 3) -> Take:
    rng = np.random.default_rng(seed)
    rest = np.array([s.rest for s in body.segments])
    angles = hold_limits(rest + rng.uniform(-0.2, 0.2, (frames, len(body.segments), 3)), body)[0]
    root = np.array(body.root_at) + rng.uniform(-0.1, 0.1, (frames, 3))
    return Take("angles", fps, body.names, class_name, angles, root, source="test")


def compile_scene(tmp_path: Path, take: str = "t.npz", fps: float = 30, frames: str = "", start: str = ""):
    src = tmp_path / "scene.mar"
    src.write_text(SCENE.format(fps=fps, frames=frames, take=take, start=start))
    diags = Diagnostics()
    return compile_path(src, diags), diags


def test_round_trip_of_the_file(tmp_path: Path) -> None:
    body = human(tmp_path)
    take = angle_take(body, 40)
    save_take(tmp_path / "t.npz", take)
    back = load_take(tmp_path / "t.npz")
    assert (back.kind, back.fps, back.names, back.class_name, back.source) == ("angles", 30.0, body.names,
                                                                                "human", "test")
    np.testing.assert_array_equal(back.angles, take.angles)
    np.testing.assert_array_equal(back.root_at, take.root_at)
    assert not list(tmp_path.glob("*.tmp"))


def test_a_figure_plays_its_take_sample_for_sample(tmp_path: Path) -> None:
    body = human(tmp_path)
    take = angle_take(body, 25)
    save_take(tmp_path / "t.npz", take)
    program, diags = compile_scene(tmp_path)
    assert program is not None, diags.items
    scene = program.scene("s")
    assert (scene.start, scene.end) == (0, 24)  # a scene without `frames` lasts as long as its take
    fig = scene.figures[0]
    assert isinstance(fig.clips[0], Samples)
    angles, root = sample_figure(fig, np.arange(25.0))
    np.testing.assert_allclose(angles, take.angles, atol=1e-12)
    np.testing.assert_allclose(root, take.root_at, atol=1e-12)


def test_from_and_resampling(tmp_path: Path) -> None:
    body = human(tmp_path)
    take = angle_take(body, 61, fps=60.0)
    save_take(tmp_path / "t.npz", take)
    program, diags = compile_scene(tmp_path, fps=30, start=" from 5")
    assert program is not None, diags.items
    fig = program.scene("s").figures[0]
    assert program.scene("s").end == 35  # 60 samples at 60 fps last one second: 30 scene frames after 5
    angles, _ = sample_figure(fig, np.array([0.0, 5.0, 6.0, 20.5, 35.0, 50.0]))
    expect = take.angles[[0, 0, 2, 31, 60, 60]]
    np.testing.assert_allclose(angles, expect, atol=1e-12)


def test_compiled_usd_holds_the_take(tmp_path: Path) -> None:
    body = human(tmp_path)
    take = angle_take(body, 12)
    save_take(tmp_path / "t.npz", take)
    (tmp_path / "scene.mar").write_text(SCENE.format(fps=30, frames="", take="t.npz", start=""))
    out = tmp_path / "scene.usda"
    assert main(["compile", str(tmp_path / "scene.mar"), "-o", str(out)]) == 0
    stage = Usd.Stage.Open(str(out))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/s/bob/Skeleton"))
    query = UsdSkel.Cache().GetSkelQuery(skel)
    root = np.array(query.GetAnimQuery().ComputeJointLocalTransforms(Usd.TimeCode(7)))[0]
    np.testing.assert_allclose(root[3, :3], take.root_at[7], atol=1e-6)  # USD matrices are row-vector


def test_missing_samples_are_filled_and_reported(tmp_path: Path) -> None:
    body = human(tmp_path)
    take = angle_take(body, 10)
    assert take.angles is not None
    expect = take.angles.copy()
    take.angles[3:6, 5, 1] = np.nan
    expect[3:6, 5, 1] = np.interp([3, 4, 5], [2, 6], [expect[2, 5, 1], expect[6, 5, 1]])
    save_take(tmp_path / "t.npz", take)
    program, diags = compile_scene(tmp_path)
    assert program is not None
    (warning,) = [d for d in diags.items if d.code == "W090"]
    assert "3 missing samples in 3 frames (first: frame 3" in warning.message and body.names[5] in warning.message
    angles, _ = sample_figure(program.scene("s").figures[0], np.arange(10.0))
    np.testing.assert_allclose(angles, expect, atol=1e-12)


def errors_of(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    assert main(["compile", str(tmp_path / "scene.mar"), "-o", str(tmp_path / "out.usda")]) == 1
    assert not (tmp_path / "out.usda").exists()
    err = capsys.readouterr().err
    match = re.search(r"scene\.mar:(\d+):(\d+): error\[(E\d+)\]: (.*)", err)
    assert match, err
    return match.group(3), err


def test_a_take_for_another_class_is_a_type_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = human(tmp_path)
    save_take(tmp_path / "t.npz", angle_take(body, 5, class_name="spider"))
    (tmp_path / "scene.mar").write_text(SCENE.format(fps=30, frames="", take="t.npz", start=""))
    code, err = errors_of(tmp_path, capsys)
    assert code == "E042" and "take t.npz is for spider; figure bob is a human" in err
    assert ":6:33:" in err and "^^^^^^^" in err  # the caret sits under the file name


@pytest.mark.parametrize(("setup", "code", "words"), [
    ("missing", "E090", "no such take file"),
    ("garbage", "E090", "not a take file"),
    ("untyped", "E091", "no class"),
    ("unknown", "E092", "`tail`, which female_50 does not have"),
])
def test_bad_takes(tmp_path: Path, capsys: pytest.CaptureFixture[str], setup: str, code: str, words: str) -> None:
    body = human(tmp_path)
    if setup == "garbage":
        (tmp_path / "t.npz").write_bytes(b"PK\x03\x04 not really a zip")
    elif setup == "untyped":
        save_take(tmp_path / "t.npz", angle_take(body, 5, class_name=""))
    elif setup == "unknown":
        take = angle_take(body, 5)
        save_take(tmp_path / "t.npz", Take("angles", 30.0, (*body.names[:-1], "tail"), "human", take.angles,
                                           take.root_at))
    (tmp_path / "scene.mar").write_text(SCENE.format(fps=30, frames="", take="t.npz", start=""))
    got, err = errors_of(tmp_path, capsys)
    assert got == code and words in err, err


def test_hostile_sizes_are_refused_before_reading(tmp_path: Path) -> None:
    """A header that claims more values than the limit is refused without allocating them."""
    import zipfile

    header = np.lib.format.header_data_from_array_1_0(np.zeros((1, 1, 3)))
    header["shape"] = (MAX_SAMPLES, 100, 3)
    path = tmp_path / "t.npz"
    good = tmp_path / "good.npz"
    save_take(good, Take("angles", 30.0, ("root",), "human", np.zeros((1, 1, 3)), np.zeros((1, 3))))
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "angles.npy":
                import io

                buf = io.BytesIO()
                np.lib.format.write_array_header_1_0(buf, header)
                data = buf.getvalue()
            dst.writestr(item, data)
    with pytest.raises(TakeError, match="more than the limit"):
        load_take(path)


def test_infinities_and_shape_mismatches_are_refused(tmp_path: Path) -> None:
    with pytest.raises(TakeError, match="infinite"):
        save_take(tmp_path / "a.npz", Take("angles", 30.0, ("root",), "c", np.full((2, 1, 3), np.inf),
                                           np.zeros((2, 3))))
    with pytest.raises(TakeError, match="names"):
        save_take(tmp_path / "b.npz", Take("points", 30.0, ("a", "b"), "", points=np.zeros((2, 3, 3))))
    with pytest.raises(TakeError, match="frame rate"):
        save_take(tmp_path / "c.npz", Take("points", 0.0, ("a",), "", points=np.zeros((2, 1, 3))))
    assert not list(tmp_path.iterdir())


def test_limits_hold_on_every_frame_of_a_take(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = human(tmp_path)
    take = angle_take(body, 8)
    assert take.angles is not None
    knee = body.index("left_leg")
    take.angles[5, knee, 1] = np.radians(150.0)  # the knee bends to 135deg at most
    save_take(tmp_path / "t.npz", take)
    (tmp_path / "scene.mar").write_text(SCENE.format(fps=30, frames="", take="t.npz", start=""))
    code, err = errors_of(tmp_path, capsys)
    assert code == "E096" and "`left_leg` y is 150.0deg at scene frame 5, outside 0deg..135deg" in err
    assert main(["compile", str(tmp_path / "scene.mar"), "--clamp", "-o", str(tmp_path / "c.usda")]) == 0
    assert "W096" in capsys.readouterr().err
    program = compile_path(tmp_path / "scene.mar", Diagnostics(), clamp=True)
    assert program is not None
    angles, _ = sample_figure(program.scene("s").figures[0], np.arange(8.0))
    assert angles[5, knee, 1] == pytest.approx(np.radians(135.0))


def point_take(tmp_path: Path, frames: int, gap: slice | None = None) -> tuple[Body, np.ndarray, np.ndarray]:
    """A point take of in-limit poses of std.human: every segment's distal joint, named after it."""
    from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
    from marionette_lang.runtime.skeleton import skeleton

    body = human(tmp_path)
    take = angle_take(body, frames, seed=11)
    assert take.angles is not None and take.root_at is not None
    for name in ("center_hip", "spine_lumbar", "spine_thoracic", "neck", "head"):  # twists no point shows
        take.angles[:, body.index(name), 2] = 0.0
    take.angles[:, body.index("center_hip")] = 0.0
    if gap is not None:  # the body holds still across the gap, so filling it in time finds the truth
        take.angles[gap.start - 1:gap.stop + 1] = take.angles[gap.start - 1]
        take.root_at[gap.start - 1:gap.stop + 1] = take.root_at[gap.start - 1]
    skel = skeleton(body)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, take.angles), take.root_at))
    points = np.empty((frames, len(body.segments), 3))
    for j, parent in enumerate(skel.parents.tolist()):
        if parent >= 0 and skel.segment_of[parent] >= 0:
            points[:, skel.segment_of[parent]] = world[:, j, :3, 3]
    points[:, 0] = world[:, 0, :3, 3]
    truth = world[:, skel.segment_joints, :3, 3].copy()
    if gap is not None:
        points[gap, body.index("left_forearm")] = np.nan
    save_take(tmp_path / "t.npz", Take("points", 30.0, body.names, "human", points=points))
    return body, truth, points


def test_a_point_take_is_solved_within_limits(tmp_path: Path) -> None:
    """Points named after segments are their distal joints: solved to angles, inside the limits at
    every frame (the solver brings bounded angles into range), and posing the figure where they are."""
    from marionette_lang.runtime.evaluate import pose_figure

    _, truth, _ = point_take(tmp_path, 300)
    program, diags = compile_scene(tmp_path)
    assert program is not None, [diags.render(d) for d in diags.items]
    assert not diags.items
    posed = pose_figure(program.scene("s").figures[0], np.arange(300.0))
    got = posed.transforms[:, posed.skel.segment_joints, :3, 3]
    np.testing.assert_allclose(got, truth, atol=1e-6)


def test_gaps_in_a_point_take_are_filled_and_reported(tmp_path: Path) -> None:
    from marionette_lang.runtime.evaluate import pose_figure

    _, truth, _ = point_take(tmp_path, 40, gap=slice(10, 20))
    program, diags = compile_scene(tmp_path)
    assert program is not None, [diags.render(d) for d in diags.items]
    (warning,) = [d for d in diags.items if d.code == "W090"]
    assert "30 missing samples in 10 frames (first: frame 10, `left_forearm`)" in warning.message
    posed = pose_figure(program.scene("s").figures[0], np.arange(40.0))
    np.testing.assert_allclose(posed.transforms[:, posed.skel.segment_joints, :3, 3], truth, atol=1e-6)


def test_a_point_take_with_strange_points_warns_about_lengths(tmp_path: Path) -> None:
    body, _, points = point_take(tmp_path, 20)
    points[:, body.index("head")] *= 1.5  # the head's top far from the neck: not the template's length
    save_take(tmp_path / "t.npz", Take("points", 30.0, body.names, "human", points=points))
    _, diags = compile_scene(tmp_path)
    assert any(d.code == "W091" and "`head`" in d.message for d in diags.items), diags.items
