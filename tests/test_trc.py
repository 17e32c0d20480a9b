"""TRC import (`marionette import trc`): OpenSim's text marker format, read as C3D is.

The real pyomeca excerpt is checked against the csv module's parse of it. For agreement with C3D,
the Vicon trial is read by ezc3d (not by this project's reader) and written out as an OpenSim TRC
file here; importing the TRC and importing the C3D must give the same take.
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main
from marionette_lang.core.take import load_take

DATA = Path(__file__).resolve().parent / "data" / "pyomeca"
TRC = DATA / "markers.trc"
VICON = DATA / "markers_analogs.c3d"


def test_real_trc_matches_a_csv_parse(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "m.npz"
    assert main(["import", "trc", str(TRC), "-o", str(out)]) == 0
    assert capsys.readouterr().out == (f"wrote {out} (51 points, 93 frames (the header announces 652) at 100 fps; "
                                       "0 of 4,743 samples missing)\n")
    rows = list(csv.reader(TRC.open(encoding="utf-8")))
    names = [n for n in rows[3][2:] if n]
    values = np.array([[float(v) for v in r[2:2 + 3 * len(names)]] for r in rows[6:] if any(r)])
    take = load_take(out)
    assert take.kind == "points" and take.class_name == "" and take.fps == 100.0 and take.names == tuple(names)
    np.testing.assert_allclose(take.points, values.reshape(len(values), -1, 3) * 0.001, rtol=1e-15)


def opensim_trc(path: Path, names: list[str], xyz: np.ndarray, rate: float) -> None:
    """xyz (F, P, 3) millimetres as OpenSim writes a TRC: tabs, a blank line after the header, missing
    markers as empty fields."""
    frames = len(xyz)
    lines = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
             "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
             f"{rate:g}\t{rate:g}\t{frames}\t{len(names)}\tmm\t{rate:g}\t1\t{frames}",
             "Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names),
             "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, len(names) + 1)), ""]
    for f in range(frames):
        cells = ["" if np.isnan(v) else repr(float(v)) for v in xyz[f].ravel()]
        lines.append(f"{f + 1}\t{f / rate:.5f}\t" + "\t".join(cells))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_the_same_trial_through_trc_and_c3d_gives_the_same_points(tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import ezc3d
    trial = ezc3d.c3d(str(VICON))
    names = [n.strip() for n in trial["parameters"]["POINT"]["LABELS"]["value"]]
    rate = float(trial["parameters"]["POINT"]["RATE"]["value"][0])
    xyz = np.asarray(trial["data"]["points"][:3], dtype=np.float64).transpose(2, 1, 0)  # NaN where invalid
    trc = tmp_path / "trial.trc"
    opensim_trc(trc, names, xyz, rate)
    assert main(["import", "trc", str(trc), "-o", str(tmp_path / "a.npz")]) == 0
    assert main(["import", "c3d", str(VICON), "-o", str(tmp_path / "b.npz")]) == 0
    a, b = load_take(tmp_path / "a.npz"), load_take(tmp_path / "b.npz")
    assert a.names == b.names and a.fps == b.fps and a.frame_count == b.frame_count == 580
    assert a.points is not None and b.points is not None
    np.testing.assert_array_equal(np.isnan(a.points), np.isnan(b.points))
    assert int(np.isnan(a.points[..., 0]).sum()) == 305  # the gaps of the file (tests/data/pyomeca/PROVENANCE.md)
    np.testing.assert_allclose(a.points, b.points, rtol=1e-12, equal_nan=True)
    assert main(["import", "trc", str(trc), "--up", "y", "-o", str(tmp_path / "y.npz")]) == 0
    y = load_take(tmp_path / "y.npz").points
    assert y is not None
    np.testing.assert_allclose(y, np.stack([a.points[..., 0], -a.points[..., 2], a.points[..., 1]], -1), rtol=1e-15)


def _small(tmp_path: Path) -> Path:
    path = tmp_path / "in.trc"
    xyz = np.arange(2 * 3 * 3, dtype=np.float64).reshape(3, 2, 3) + 1
    opensim_trc(path, ["A", "B"], xyz, 50.0)
    return path


BAD = [  # (old, new) in the small file's text, code, line, column, a piece of the message
    ("PathFileType", "ply", "E118", 1, 1, "not a TRC file"),
    ("\tmm\t", "\tft\t", "E118", 3, 11, "unknown Units `ft`"),
    ("50\t50\t3\t2", "50\t50\t3\t3", "E118", 4, 1, "line 4 names 2 marker(s), but `NumMarkers` is 3"),
    ("\t8.0\t", "\teight\t", "E119", 8, 15, "`eight` is not a number"),
    ("\t18.0\n", "\n", "E119", 9, 1, "line 9 holds 7 fields; each frame has 8"),
    ("50\t50\t3", "0\t50\t3", "E118", 3, 1, "`DataRate` 0 is not a rate"),
]


@pytest.mark.parametrize(("old", "new", "code", "line", "col", "message"), BAD, ids=[b[5][:20] for b in BAD])
def test_bad_trc_is_located_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str,
                                               new: str, code: str, line: int, col: int, message: str) -> None:
    src = _small(tmp_path)
    text = src.read_text()
    assert old in text
    src.write_text(text.replace(old, new, 1))
    assert main(["import", "trc", str(src), "-o", str(tmp_path / "out.npz")]) == 1
    err = capsys.readouterr().err
    assert f"{src}:{line}:{col}: error[{code}]: " in err and message in err, err
    assert "hint:" in err and "^" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.trc"]


def test_small_trc_values_and_gaps(tmp_path: Path) -> None:
    src = _small(tmp_path)
    text = src.read_text().replace("\t7.0\t8.0\t9.0", "\tNaN\tNaN\tNaN").replace("\t16.0\t17.0\t18.0", "\t0\t0\t0")
    src.write_text(text)
    assert main(["import", "trc", str(src)]) == 0  # default OUT: in.npz beside it
    points = load_take(tmp_path / "in.npz").points
    assert points is not None
    want = np.arange(18, dtype=np.float64).reshape(3, 2, 3) + 1
    want[1, 0] = want[2, 1] = np.nan  # NaN, and all three exactly 0, are gaps
    np.testing.assert_allclose(points, want * 0.001, rtol=1e-15)


def test_short_rows_cannot_claim_more_than_the_file_holds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    count = 20_000
    src = tmp_path / "in.trc"
    head = ["PathFileType\t4\t(X/Y/Z)\tin.trc", "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits",
            f"100\t100\t300\t{count}\tmm", "Frame#\tTime\t" + "\t".join(f"m{i}\t\t" for i in range(count)),
            "\t\tX1", ""]
    rows = [f"{f}\t{f / 100}" for f in range(1, 300)] + ["300\t2.99\t" + "\t".join(["1"] * 3 * count)]
    src.write_text("\n".join(head + rows) + "\n")  # 300 frames of 20,000 markers: 144 MB from a 0.3 MB file
    assert main(["import", "trc", str(src), "-o", str(tmp_path / "out.npz")]) == 1
    assert f"{src}:7:1: error[E119]: 300 frames of 20,000 markers would take 0.1 GB" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.trc"]
