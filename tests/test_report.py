"""`marionette solve --report DIR` (issue 14, item 7): a real solve of a simulated take, its report
read back (links, PNGs through OpenImageIO, the index's numbers against numbers recomputed here
from the pipeline's arrays), byte-identical on a second run, and the folders it refuses."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from test_pipeline import save_calibrated_rig

from marionette_lang.cli import main
from marionette_lang.compiler import compile_path
from marionette_lang.core.diagnostics import Diagnostics
from marionette_lang.runtime.fk import joint_angles, local_transforms, world_transforms
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.tracking import RECORDINGS
from marionette_lang.tracking.simulator.leds import garment
from marionette_lang.tracking.simulator.simulate import simulate_frames
from marionette_lang.tracking.solving.pipeline import named_tracker, process_take
from marionette_lang.tracking.wire.mtake import MtakeWriter

WALK = "use std.human\nscene w { fps 30; frames 0..30; figure ann : human { walk { steps 4 } } }\n"
TRACKER = 'use std.human\ntracker suit for human {{\n  calibration "calib/rig.json"\n  rate 120Hz\n{leds}\n}}\n'


class Tables(HTMLParser):
    """Each <table id=...> of a page as rows of cell texts, and every href and img src."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.links: list[str] = []
        self.images: list[str] = []
        self._table: str | None = None
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        got = dict(attrs)
        if tag == "table":
            self._table = got["id"]
            self.tables[self._table or ""] = []
        elif tag == "tr" and self._table:
            self.tables[self._table].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "a":
            self.links.append(got["href"] or "")
        elif tag == "img":
            self.images.append(got["src"] or "")

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._table and self._cell is not None:
            self.tables[self._table][-1].append("".join(self._cell))
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def rows(page: Tables, ident: str) -> dict[str, list[str]]:
    """A table's body rows by their first cell."""
    return {row[0]: row[1:] for row in page.tables[ident][1:]}


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 1 s walk filmed by the simulator with occlusion, its calibrated rig, and the garment's tracker;
    then `marionette solve ... --report rep`."""
    root = tmp_path_factory.mktemp("report")
    (root / "walk.mar").write_text(WALK)
    walk = compile_path(root / "walk.mar", Diagnostics(), recordings=RECORDINGS)
    assert walk is not None
    data, _ = simulate_frames(walk.scene("w"), "ann", 120.0, 0.3, True, 0.0, seed=1)
    with MtakeWriter(root / "walk.mtake", {"rate": 120.0}) as writer:
        writer.write_frames(data)
    (root / "calib").mkdir()
    save_calibrated_rig(root / "calib/rig.json", seed=11, noise=0.3)
    body = walk.scene("w").figures[0].body
    wear = garment(body)
    leds = "\n".join(f"  led {' '.join(str(i) for i in np.flatnonzero(wear.group == g))} -> {body.names[s]}"
                     for g, s in enumerate(wear.groups))
    (root / "suit.mar").write_text(TRACKER.format(leds=leds))
    assert solve(root, "rep") == 0
    return root


def solve(root: Path, report: str, *extra: str) -> int:
    return main(["solve", str(root / "walk.mtake"), "--tracker", "suit", str(root / "suit.mar"),
                 "-o", str(root / "out.npz"), "--report", str(root / report), *extra])


@pytest.fixture(scope="module")
def arrays(project: Path):  # type: ignore[no-untyped-def]
    """The pipeline's result for the same take, and what the report should say, computed here."""
    program = compile_path(project / "suit.mar", Diagnostics(), recordings=RECORDINGS)
    assert program is not None
    tracker, body = named_tracker(program, "suit")
    out = process_take(project / "walk.mtake", tracker, body)
    skel = skeleton(body)
    joints = world_transforms(skel, local_transforms(skel, joint_angles(skel, out.angles), out.root_at))[..., :3, 3]
    child = {int(skel.segment_of[skel.parents[j]]): j for j in range(1, skel.size)}  # a segment's distal joint
    segments = [g.segment for g in tracker.groups]
    residuals = np.linalg.norm(out.observed - joints[:, [child[s] for s in segments]], axis=-1)
    return out, tracker, body, residuals


def test_the_index_links_every_figure_and_each_is_a_drawn_png(project: Path) -> None:
    folder = project / "rep"
    page = Tables((folder / "index.html").read_text(encoding="utf-8"))
    pngs = sorted(p.name for p in folder.glob("*.png"))
    assert {"residuals.png", "gaps.png"} <= set(pngs) and any(p.startswith("angles-") for p in pngs)
    assert sorted(set(page.links)) == pngs and sorted(set(page.images)) == pngs
    assert sorted(p.name for p in folder.iterdir()) == sorted([*pngs, "index.html"])  # nothing else left
    assert not list(project.glob(".rep.*"))  # no temporary folder beside it
    for name in pngs:
        image = oiio.ImageBuf(str(folder / name))
        spec = image.spec()
        assert not image.has_error and spec.width == 1100 and 150 < spec.height < 1200, (name, spec.height)
        pixels = image.get_pixels(oiio.FLOAT)[..., :3]
        ink = (pixels.min(axis=-1) < 0.9).mean()  # the share of pixels that are not white or nearly so
        assert 0.01 < ink < 0.9, (name, ink)
        assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 20, name


def test_the_index_numbers_are_the_arrays(project: Path, arrays) -> None:  # type: ignore[no-untyped-def]
    out, tracker, body, residuals = arrays
    page = Tables((project / "rep" / "index.html").read_text(encoding="utf-8"))
    names = [body.names[g.segment] for g in tracker.groups]
    seen = np.isfinite(out.observed).all(-1)
    assert np.array_equal(seen, np.isfinite(residuals)) and not seen.all()  # occlusion left gaps to show
    markers = rows(page, "markers")
    assert list(markers) == names
    for m, name in enumerate(names):
        share, gap, rms, top = markers[name]
        mine = residuals[seen[:, m], m]
        assert float(share.rstrip("%")) == pytest.approx(100 * seen[:, m].mean(), abs=0.051)
        longest = max((len(r) for r in re.findall("0+", "".join("1" if v else "0" for v in seen[:, m]))), default=0)
        assert gap == f"{longest / out.rate:.2f}", name
        if not len(mine):  # never seen: no residual to give
            assert rms == top == "–", name
            continue
        assert float(rms) == pytest.approx(1e3 * np.sqrt(np.mean(mine**2)), abs=0.0051), name
        assert float(top) == pytest.approx(1e3 * mine.max(), abs=0.0051), name
    overview = rows(page, "overview")
    every = residuals[seen]
    assert float(overview["residual RMS (mm)"][0]) == pytest.approx(1e3 * np.sqrt(np.mean(every**2)), abs=0.0051)
    assert float(overview["residual max (mm)"][0]) == pytest.approx(1e3 * every.max(), abs=0.0051)
    assert int(overview["frames"][0]) == len(out.angles)
    frame_rms = np.array([np.sqrt(np.mean(r[np.isfinite(r)] ** 2)) if np.isfinite(r).any() else -1.0
                          for r in residuals])
    worst = [int(f) for f in np.argsort(-frame_rms, kind="stable")[:5]]
    assert [int(f) for f in rows(page, "worst")] == worst
    assert float(rows(page, "worst")[str(worst[0])][1]) == pytest.approx(1e3 * frame_rms[worst[0]], abs=0.0051)


def test_the_limits_table_counts_the_frames_at_each_limit(project: Path, arrays) -> None:  # type: ignore[no-untyped-def]
    out, _, body, _ = arrays
    expected = []
    for s, seg in enumerate(body.segments):
        for a, limit in enumerate(seg.limits):
            if limit is None or limit[0] == limit[1]:
                continue
            for bound, near in (("low", out.angles[:, s, a] - limit[0] <= np.radians(0.5)),
                                ("high", limit[1] - out.angles[:, s, a] <= np.radians(0.5))):
                if near.any():
                    runs = [len(r) for r in re.findall("1+", "".join("1" if n else "0" for n in near))]
                    expected.append([seg.name, "xyz"[a], bound, str(int(near.sum())), f"{max(runs) / out.rate:.2f}"])
    assert expected, "the walk straightens its knees: some limit should be reached"
    page = Tables((project / "rep" / "index.html").read_text(encoding="utf-8"))
    got = [[r[0], r[1], r[2], r[4], r[6]] for r in page.tables["limits"][1:]]
    assert got == expected


def test_a_second_report_of_the_same_take_is_byte_identical(project: Path, arrays) -> None:  # type: ignore[no-untyped-def]
    """The same arrays through `write_report` in this process give the files `solve` wrote in its run,
    byte for byte, and replacing that earlier report with them is allowed."""
    from marionette_lang.report import is_report, problem, write_report
    from marionette_lang.tracking.solving.pipeline import group_residuals

    out, tracker, body, residuals = arrays
    first = {p.name: p.read_bytes() for p in (project / "rep").iterdir()}
    assert is_report(project / "rep") and problem(project / "rep", [], force=False) is None
    assert np.array_equal(group_residuals(out, tracker, body), residuals, equal_nan=True)
    write_report(project / "again", rate=out.rate, joint_names=body.names, angles=out.angles,
                 limits=[s.limits for s in body.segments], marker_names=[body.names[g.segment] for g in tracker.groups],
                 residuals=residuals, gaps=np.isfinite(out.observed).all(-1),
                 parents=[s.parent for s in body.segments], title="walk.mtake via suit")
    assert {p.name: p.read_bytes() for p in (project / "again").iterdir()} == first
    assert solve(project, "again") == 0  # an earlier report is replaced without --force
    assert {p.name: p.read_bytes() for p in (project / "again").iterdir()} == first


def test_a_folder_that_is_not_a_report_is_refused_before_any_work(project: Path,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    mine = project / "notes"
    mine.mkdir()
    (mine / "todo.txt").write_text("keep me")
    (project / "out.npz").unlink(missing_ok=True)
    assert solve(project, "notes") == 1
    assert "is not an earlier report" in capsys.readouterr().err
    assert (mine / "todo.txt").read_text() == "keep me" and not (project / "out.npz").exists()
    from marionette_lang.report import problem

    assert problem(mine, [], force=True) is None  # --force would replace it


def test_a_folder_holding_an_input_is_refused_even_with_force(project: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["solve", str(project / "walk.mtake"), "--tracker", "suit", str(project / "suit.mar"),
                 "-o", str(project / "out.npz"), "--report", str(project), "--force"])
    assert code == 1 and "which replacing it would delete" in capsys.readouterr().err
    assert (project / "walk.mtake").exists()


def test_solve_without_report_does_not_import_matplotlib() -> None:
    code = ("import sys\nfrom marionette_lang.cli import main\n"
            "try:\n    main(['solve', '--help'])\nexcept SystemExit:\n    pass\n"
            "print([m for m in sys.modules if m.split('.')[0] == 'matplotlib' or m == 'marionette_lang.report'])")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert run.stdout.strip().splitlines()[-1] == "[]", run.stdout + run.stderr


def test_a_failed_build_leaves_the_old_report_and_no_temporary_folder(tmp_path: Path) -> None:
    from marionette_lang.report.folder import write_folder

    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "index.html").write_text("old")

    def half(folder: Path) -> None:
        (folder / "a.png").write_bytes(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_folder(tmp_path / "rep", half)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
    assert [p.name for p in (tmp_path / "rep").iterdir()] == ["index.html"]


def test_a_killed_runs_temporary_folder_is_removed_by_the_next_report(tmp_path: Path) -> None:
    from marionette_lang.report.folder import write_folder

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True,
                          check=True)
    dead = int(gone.stdout)  # that process has exited: its pid names no running writer
    left = tmp_path / f".rep.{dead}.k3j2h1g0.tmp"
    left.mkdir()
    (left / "a.png").write_bytes(b"half")
    live = tmp_path / f".rep.{os.getpid()}.live.tmp"  # ours: a running writer's folder is never touched
    live.mkdir()
    write_folder(tmp_path / "rep", lambda folder: (folder / "index.html").write_text("new"))
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["rep", live.name])
    assert (tmp_path / "rep" / "index.html").read_text() == "new"
