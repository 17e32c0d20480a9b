"""C3D import (`marionette import c3d`): markers as a points take, gaps kept missing.

Files are written with the `c3d` package's own Writer (float and integer formats), so the
expected values are known exactly, then cut short or corrupted for the error cases. The real
Vicon file is read a second time with the `c3d` Reader directly, as the reference.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest

from marionette_lang.cli import main
from marionette_lang.core.take import load_take

VICON = Path(__file__).resolve().parent / "data" / "pyomeca" / "markers_analogs.c3d"
LABELS = ["LASI", " RASI ", "LASI", ""]


def write_c3d(path: Path, scale: float = -1.0, frames: int = 6, units: str = "mm") -> np.ndarray:
    """A small C3D (4 markers at 50 Hz); returns the (F, P, 3) coordinates it holds, NaN where missing."""
    rng = np.random.default_rng(7)
    xyz = np.round(rng.normal(size=(frames, len(LABELS), 3)) * 500, 1)
    writer = c3d.Writer(point_rate=50.0, point_scale=scale, point_units=units.ljust(4))
    want = xyz.copy()
    for f in range(frames):
        pts = np.zeros((len(LABELS), 5), np.float32)
        pts[:, :3] = xyz[f]
        pts[:, 3] = 1.0
        if f == 2:
            pts[1, :3] = 0.0  # a gap as Vicon writes it: all zeros
            want[f, 1] = np.nan
        if f == 4:
            pts[3, 3] = -1.0  # a gap flagged by the residual
            want[f, 3] = np.nan
        writer.add_frames([(pts, np.array([[]]))])
    writer.set_point_labels(LABELS)
    buffer = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer.write(buffer)
    path.write_bytes(buffer.getvalue())
    return want


@pytest.mark.parametrize(("scale", "tol"), [(-1.0, 1e-12), (0.1, 0.1001)], ids=["float", "integer"])
def test_markers_become_a_points_take(tmp_path: Path, capsys: pytest.CaptureFixture[str], scale: float,
                                      tol: float) -> None:
    want = write_c3d(tmp_path / "trial.c3d", scale)
    out = tmp_path / "trial.npz"
    assert main(["import", "c3d", str(tmp_path / "trial.c3d"), "-o", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out} (4 points, 6 frames at 50 fps; 2 of 24 samples missing)\n"
    take = load_take(out)
    assert take.kind == "points" and take.class_name == "" and take.fps == 50.0
    assert take.names == ("LASI", "RASI", "LASI_2", "point_4")  # stripped, made unique, blanks named
    assert take.points is not None
    np.testing.assert_array_equal(np.isnan(take.points), np.isnan(want))
    np.testing.assert_allclose(take.points, want * 0.001, atol=tol * 0.001)  # mm -> m, z up as recorded


def test_up_y_turns_the_lab_frame(tmp_path: Path) -> None:
    want = write_c3d(tmp_path / "t.c3d", units="m")
    assert main(["import", "c3d", str(tmp_path / "t.c3d"), "--up", "y"]) == 0  # default OUT: t.npz beside it
    points = load_take(tmp_path / "t.npz").points
    assert points is not None
    np.testing.assert_allclose(points, np.stack([want[..., 0], -want[..., 2], want[..., 1]], axis=-1), atol=1e-12)


def test_real_vicon_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "vicon.npz"
    assert main(["import", "c3d", str(VICON), "-o", str(out)]) == 0
    take = load_take(out)
    with VICON.open("rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(handle)
        frames = np.array([p[:, :4] for _, p, _ in reader.read_frames()])
        labels = [s.strip() for s in reader.point_labels]
        rate, units = reader.point_rate, reader.get("POINT:UNITS").string_value.strip()
    scale = {"mm": 0.001, "m": 1.0, "cm": 0.01}[units]
    missing = (frames[..., 3] < 0) | (frames[..., :3] == 0).all(axis=-1)
    assert take.points is not None and take.points.shape == (*frames.shape[:2], 3)
    assert take.fps == rate and take.names == tuple(labels)  # this file's labels are already unique
    np.testing.assert_array_equal(np.isnan(take.points).all(axis=-1), missing)
    np.testing.assert_allclose(take.points[~missing], frames[..., :3][~missing] * scale, rtol=1e-6)
    assert f"{int(missing.sum()):,} of {missing.size:,} samples missing" in capsys.readouterr().out
    # What the file's provenance note (tests/data/pyomeca/SOURCE.md) says it holds.
    assert (len(take.names), take.frame_count, take.fps, int(missing.sum())) == (51, 580, 100.0, 305)


def test_truncated_c3d_names_the_frame_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "t.c3d"
    write_c3d(src)
    data = src.read_bytes()
    cut = tmp_path / "cut.c3d"
    data_start = (data[16] + 256 * data[17] - 1) * 512  # header word 9: the first data block
    cut.write_bytes(data[: data_start + 3 * 4 * 4 * 4 + 10])  # three whole frames of 4 float markers, then a bit
    out = tmp_path / "out" / "x.npz"
    out.parent.mkdir()
    assert main(["import", "c3d", str(cut), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert f"{cut}:1:1: error[E116]: the file is truncated: it ends in frame 4 (3 of 6 frames, 1..6, are complete)" \
        in err and "hint:" in err
    assert list(out.parent.iterdir()) == []


@pytest.mark.parametrize(("data", "message"), [
    (b"HIERARCHY\nROOT Hips\n", "not a C3D file (its second byte is not the C3D mark 0x50)"),
    (b"\x02\x50" + bytes(100), "not a readable C3D file"),
    (b"", "not a C3D file"),
], ids=["bvh", "broken-header", "empty"])
def test_not_a_c3d(tmp_path: Path, capsys: pytest.CaptureFixture[str], data: bytes, message: str) -> None:
    src = tmp_path / "bad.c3d"
    src.write_bytes(data)
    assert main(["import", "c3d", str(src), "-o", str(tmp_path / "x.npz")]) == 1
    assert f"{src}:1:1: error[E115]: {message}" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_outputs_and_usage(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_c3d(tmp_path / "t.c3d")
    assert main(["import", "c3d", str(tmp_path / "t.c3d"), "-o", str(tmp_path / "t.mar")]) == 1
    assert main(["import", "c3d", str(tmp_path / "nope.c3d"), "-o", str(tmp_path / "t.npz")]) == 1
    err = capsys.readouterr().err
    assert "error[E060]" in err and "error[E100]: cannot read" in err
    assert main(["import", "c3d", str(tmp_path / "t.c3d"), "--up", "x"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.c3d"]


def ezc3d_file(path: Path, points: int = 3, analogs: int = 0, units: list[str] | None = None,
               start_field: bool = False) -> np.ndarray:
    """A C3D written by ezc3d (the format's reference implementation); returns its (F, P, 3) points in file
    units, as ezc3d reads them back."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import ezc3d
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["UNITS"]["value"] = units or ["mm"]
    c["parameters"]["POINT"]["LABELS"]["value"] = [f"M{i}" for i in range(points)]
    xyz = np.ones((4, points, 7))
    xyz[:3] = np.random.default_rng(points + analogs).uniform(-900, 900, (3, points, 7))
    c["data"]["points"] = xyz
    if analogs:
        c["parameters"]["ANALOG"]["RATE"]["value"] = [1000.0]
        c["parameters"]["ANALOG"]["LABELS"]["value"] = [f"A{i}" for i in range(analogs)]
        c["data"]["analogs"] = np.random.default_rng(1).normal(size=(1, analogs, 70))
    if start_field:
        c.add_parameter("TRIAL", "ACTUAL_START_FIELD", [[1], [0]])  # dimensions [2, 1], as Theia3D writes it
    c.write(str(path))
    back = ezc3d.c3d(str(path))
    return np.asarray(back["data"]["points"][:3]).transpose(2, 1, 0)


def test_ezc3d_scalar_analog_scale_reads(tmp_path: Path) -> None:
    src = tmp_path / "one_analog.c3d"
    want = ezc3d_file(src, analogs=1)  # one analog channel: ezc3d writes ANALOG:SCALE and OFFSET as scalars
    with src.open("rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert c3d.Reader(handle).get("ANALOG:SCALE").dimensions == []
    assert main(["import", "c3d", str(src), "-o", str(tmp_path / "t.npz")]) == 0
    take = load_take(tmp_path / "t.npz")
    assert take.names == ("M0", "M1", "M2")
    np.testing.assert_allclose(take.points, want * 0.001, rtol=1e-6)


def test_ezc3d_no_points_with_a_theia_start_field_is_e117(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "theia.c3d"
    ezc3d_file(src, points=0, analogs=2, start_field=True)
    assert main(["import", "c3d", str(src), "-o", str(tmp_path / "t.npz")]) == 1
    assert f"{src}:1:1: error[E117]: the file holds no 3D points" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["theia.c3d"]


def test_a_theia_start_field_on_a_file_with_points_reads(tmp_path: Path) -> None:
    src = tmp_path / "theia.c3d"
    want = ezc3d_file(src, points=2, start_field=True)
    assert main(["import", "c3d", str(src), "-o", str(tmp_path / "t.npz")]) == 0
    np.testing.assert_allclose(load_take(tmp_path / "t.npz").points, want * 0.001, rtol=1e-6)


def test_per_point_units_that_agree_are_accepted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "optotrak.c3d"
    want = ezc3d_file(src, points=3, units=["mm"] * 3)  # as an Optotrak file gives them
    assert main(["import", "c3d", str(src), "-o", str(tmp_path / "t.npz")]) == 0
    take = load_take(tmp_path / "t.npz")
    assert take.meta["c3d_units"] == "mm"
    np.testing.assert_allclose(take.points, want * 0.001, rtol=1e-6)
    mixed = tmp_path / "mixed.c3d"
    ezc3d_file(mixed, points=3, units=["mm", "m", "mm"])
    assert main(["import", "c3d", str(mixed), "-o", str(tmp_path / "m.npz")]) == 1
    err = capsys.readouterr().err
    assert f"{mixed}:1:1: error[E117]: POINT:UNITS gives the points different units (m, mm)" in err and "hint:" in err
    assert not (tmp_path / "m.npz").exists()
