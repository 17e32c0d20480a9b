"""A lab's real trial on std.human (issue 14's real-data acceptance): shared/data/pyomeca's Vicon
capture (tests/data/pyomeca, 43 upper-body markers at 100 Hz) through std.markers' `upper_body`,
fitted to the subject with `marionette calibrate-subject`, then solved and played. OpenSim's own
inverse kinematics of the same trial (inverse_kin.mot) is the reference for the elbow."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main
from marionette_lang.core.take import load_take

DATA = Path(__file__).resolve().parent / "data" / "pyomeca"


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The trial, a file using std.markers, and the subject calibrated on it."""
    folder = tmp_path_factory.mktemp("pyomeca")
    shutil.copy(DATA / "markers_analogs.c3d", folder / "trial.c3d")
    (folder / "sets.mar").write_text("marionette 1\nuse std.markers\n", encoding="utf-8")
    code = main(["calibrate-subject", str(folder / "trial.c3d"), "--tracker", "upper_body", str(folder / "sets.mar"),
                 "-o", str(folder / "daphnee.mar")])
    assert code == 0
    (folder / "play.mar").write_text(
        "marionette 1\nuse \"daphnee.mar\"\nscene trial {\n  fps 100\n"
        "  figure d : daphnee { take \"trial.c3d\" via daphnee_markers }\n}\n", encoding="utf-8")
    return folder


def test_the_subject_file_compiles_and_says_its_fit(lab: Path) -> None:
    text = (lab / "daphnee.mar").read_text(encoding="utf-8")
    assert "species daphnee : human {" in text and "tracker daphnee_markers for human {" in text
    assert text.count("  marker ") == 43 and 'label "ASISr"' in text
    assert main(["check", str(lab / "play.mar")]) == 0


def test_the_trial_drives_std_human_within_opensims_guideline(lab: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Marker residuals over the whole trial (580 frames): RMS at most 15 mm, max at most 40 mm."""
    capsys.readouterr()
    assert main(["solve", str(lab / "trial.c3d"), "--tracker", "daphnee_markers", "--species", "daphnee",
                 str(lab / "play.mar"), "-o", str(lab / "solved.npz")]) == 0
    take = load_take(lab / "solved.npz")
    rms, peak = float(take.meta["marker_rms_mm"]), float(take.meta["marker_max_mm"])
    print(f"pyomeca trial via upper_body, calibrated: residual RMS {rms:.1f} mm, max {peak:.1f} mm")
    assert take.frame_count == 580 and rms <= 15.0 and peak <= 40.0
    assert "warning" not in capsys.readouterr().err


def test_the_elbow_follows_opensims_inverse_kinematics(lab: Path) -> None:
    """std.human's elbow (right_forearm y, flexion negative) against OpenSim's elbow_flexion over the
    88 rows the .mot covers (1.56 s to 2.43 s): correlation at least 0.99, RMS difference under 10 deg."""
    if not (lab / "solved.npz").exists():
        assert main(["solve", str(lab / "trial.c3d"), "--tracker", "daphnee_markers", "--species", "daphnee",
                     str(lab / "play.mar"), "-o", str(lab / "solved.npz")]) == 0
    take = load_take(lab / "solved.npz")
    assert take.angles is not None
    rows = [r for r in csv.reader((DATA / "inverse_kin.mot").open(encoding="utf-8"))]
    head = rows.index(next(r for r in rows if r and r[0] == "time"))
    columns = rows[head]
    mot = np.array([[float(x) for x in r[:len(columns)]] for r in rows[head + 1:] if r and r[0]])
    times = np.arange(take.frame_count) / take.fps
    ours = -np.degrees(np.interp(mot[:, 0], times, take.angles[:, take.names.index("right_forearm"), 1]))
    theirs = mot[:, columns.index("elbow_flexion")]
    corr = float(np.corrcoef(ours, theirs)[0, 1])
    rms = float(np.sqrt(((ours - theirs) ** 2).mean()))
    print(f"elbow flexion against inverse_kin.mot: r = {corr:.4f}, RMS difference {rms:.1f} deg, "
          f"mean {float((ours - theirs).mean()):+.1f} deg")
    assert corr >= 0.99 and rms < 10.0


def test_calibrate_subject_refuses_what_it_cannot_use(lab: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = lab / "x.mar"
    capsys.readouterr()
    assert main(["calibrate-subject", str(lab / "trial.c3d"), "--tracker", "upper_body", str(lab / "sets.mar"),
                 "-o", str(out), "--static", "900"]) == 1
    assert "--static 900 is not a frame or A..B range within 0..579" in capsys.readouterr().err
    assert main(["calibrate-subject", str(lab / "trial.c3d"), "--tracker", "nope", str(lab / "sets.mar"),
                 "-o", str(out)]) == 1
    assert "no tracker `nope`" in capsys.readouterr().err
    assert main(["calibrate-subject", str(lab / "trial.c3d"), "--tracker", "upper_body", str(lab / "sets.mar"),
                 "-o", str(lab / "sets.mar")]) == 1
    assert not out.exists()
