"""Hostile inputs (issue 13, item 1): every input path ends in a located diagnostic and exit 1.

Each case is one of the issue's reproducers, built for real: `.npz` takes crafted member by member
with zipfile and numpy's .npy headers, `.mtake` takes crafted record by record, real FIFOs,
symbolic links to /dev/zero, folders, sparse files of many GB, a read-only folder. All run through
the real command line: in this process (`cli.main`, under a SIGALRM hang guard) where nothing can
cost memory, and in a subprocess under RLIMIT_AS = 1 GB where a hostile size could.

The small crafted files are kept in tests/fixtures/hostile/ (`python tests/test_hostile_inputs.py`
rewrites them from the crafting code below; a test checks they are what it makes).
"""

from __future__ import annotations

import io
import json
import os
import re
import resource
import signal
import struct
import subprocess
import sys
import zipfile
import zlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from marionette_lang.cli import main
from marionette_lang.core.take import load_take
from marionette_lang.tracking.optics.camera import default_rig, save_rig
from marionette_lang.tracking.wire import mtake
from marionette_lang.tracking.wire.protocol import Frame, encode_frame

FIXTURES = Path(__file__).parent / "fixtures" / "hostile"
GUARD_SECONDS = 10  # a hang guard, not a speed test
MEMORY = 1 << 30  # RLIMIT_AS of the subprocess runs: the "under 1 GB"
LOCATED = re.compile(r"^\S+:\d+:\d+: error\[E\d{3}\]: ", re.M)
ANY_ERROR = re.compile(r"error\[E\d{3}\]: |: error: ", re.M)

TAKE_SCENE = """use std.human
scene s {{
  fps 30fps
  figure bob : female_50 {{ take "{take}" }}
}}
"""
TRACKED_SCENE = """use std.human
tracker suit for human {{
  rate 120Hz
  calibration "{rig}"
  led 6 7 8 -> left_forearm
}}
scene s {{
  fps 30fps
  figure bob : female_50 {{ take "{take}" via suit }}
}}
"""

# -- crafting .npz takes ------------------------------------------------------------------------


def npy(array: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.lib.format.write_array(out, array, allow_pickle=False)
    return out.getvalue()


def npy_header(descr: str, shape: tuple[int, ...], data: bytes = b"") -> bytes:
    """A .npy member with any header at all: the declared dtype and shape need not match `data`."""
    out = io.BytesIO()
    np.lib.format.write_array_header_1_0(out, {"descr": descr, "fortran_order": False, "shape": shape})
    return out.getvalue() + data


def npz(members: dict[str, bytes]) -> bytes:
    """A zip of the members as given, with fixed dates so the bytes are the same every time."""
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        for name, data in members.items():
            archive.writestr(zipfile.ZipInfo(name, date_time=(2026, 1, 1, 0, 0, 0)), data, zipfile.ZIP_DEFLATED)
    return out.getvalue()


def take_members() -> dict[str, bytes]:
    """The members of a valid two-frame angles take of class human, as save_take writes them."""
    return {
        "format.npy": npy(np.array("marionette-take")), "version.npy": npy(np.array(1)),
        "kind.npy": npy(np.array("angles")), "fps.npy": npy(np.array(30.0)),
        "names.npy": npy(np.array(["center_hip"])), "class.npy": npy(np.array("human")),
        "source.npy": npy(np.array("test")), "angles.npy": npy(np.zeros((2, 1, 3))),
        "root_at.npy": npy(np.zeros((2, 3))),
    }


def with_members(**changes: bytes | None) -> bytes:
    members = take_members()
    for key, value in changes.items():
        if value is None:
            del members[f"{key}.npy"]
        else:
            members[f"{key}.npy"] = value
    return npz(members)


# name -> (the file's bytes, what the message must say)
NPZ_CASES: dict[str, tuple[Callable[[], bytes], str]] = {
    "object_dtype": (lambda: with_members(names=npy_header("|O", (1,), b"\x80\x04N."))
                     , "'names' holds object values"),
    "string_fps": (lambda: with_members(fps=npy(np.array("30"))), "'fps' must be a number"),
    "string_angles": (lambda: with_members(angles=npy(np.full((2, 1, 3), "x"))), "'angles' must be a number"),
    "string_root_at": (lambda: with_members(root_at=npy(np.full((2, 3), "0.0"))), "'root_at' must be a number"),
    "member_without_npy": (lambda: npz({**take_members(), "notes.txt": b"hello"}), "'notes.txt' is not a .npy"),
    "short_data": (lambda: with_members(angles=npy_header("<f8", (2, 1, 3), b"\0" * 8)), "'angles' is cut short"),
    "short_names": (lambda: with_members(names=npy_header("<U10", (3,), b"\0" * 12)), "'names' is cut short"),
    "version_vector": (lambda: with_members(version=npy(np.array([1, 0]))), "'version' must be one value"),
    "empty_file": (lambda: b"", "not a take file"),
    "names_declared_huge": (lambda: with_members(names=npy_header("<U1", (500_000_000,), b"\0" * 4096)),
                            "'names' holds 500,000,000 names, more than the limit"),
    "names_declared_wide": (lambda: with_members(names=npy_header("<U100000000", (1,), b"\0" * 4096)),
                            "'names' declares 400,000,000 bytes, more than the limit"),
    "angles_declared_huge": (lambda: with_members(angles=npy_header("<f8", (10**9, 100, 3))),
                             "'angles' holds 300,000,000,000 values, more than the limit"),
    "kind_number": (lambda: with_members(kind=npy(np.array(7))), "'kind' must be text"),
    "angles_2d": (lambda: with_members(angles=npy(np.zeros((2, 3)))), "'angles' must be an array of 3 dimensions"),
    "no_names": (lambda: with_members(names=None), "needs a 'names' array"),
    "bad_npy_header": (lambda: with_members(names=b"\x93NUMPY\x01\x00\x10\x00{'descr': oops}   \n"),
                       "member 'names' is not a readable .npy array"),
    "npy_version_3": (lambda: with_members(names=b"\x93NUMPY\x03\x00" + b"\0" * 16),
                      ".npy format version 3.0 is not supported"),
    "not_a_zip": (lambda: b"PK\x03\x04 this is not a zip at all", "not a take file"),
}

# -- crafting .mtake takes ----------------------------------------------------------------------


def mtake_head(text: bytes) -> bytes:
    return mtake._HEAD.pack(mtake.MAGIC, mtake.VERSION, len(text)) + text + struct.pack("<I", zlib.crc32(text))


GOOD_HEAD = json.dumps({"format": "marionette-mtake", "rate": 120}).encode()
EVENT = {"kind": "lost", "offset": 0, "frame_number": 3, "count": 1, "message": "lost", "hint": ""}


def event(**changes: object) -> bytes:
    fields = {k: v for k, v in {**EVENT, **changes}.items() if v is not ...}
    return mtake._record(mtake.EVENT, json.dumps(fields).encode())


MTAKE_CASES: dict[str, tuple[Callable[[], bytes], str]] = {
    "note_bad_json": (lambda: mtake_head(GOOD_HEAD) + mtake._record(mtake.NOTE, b"{not json"),
                      "the note record at byte 61 is not valid JSON"),
    "note_not_utf8": (lambda: mtake_head(GOOD_HEAD) + mtake._record(mtake.NOTE, b"\xff\xfe"),
                      "the note record at byte 61 is not valid JSON"),
    "note_not_object": (lambda: mtake_head(GOOD_HEAD) + mtake._record(mtake.NOTE, b"[1, 2]"),
                        "the note record at byte 61 is not a JSON object"),
    "event_missing_key": (lambda: mtake_head(GOOD_HEAD) + event(hint=...), "has no 'hint'"),
    "event_unknown_kind": (lambda: mtake_head(GOOD_HEAD) + event(kind="boom"), "unknown event kind 'boom'"),
    "event_wrong_type": (lambda: mtake_head(GOOD_HEAD) + event(offset="x"), "'offset' is 'x', of the wrong type"),
    "header_bad_json": (lambda: mtake_head(b"{oops"), "the take's header is not valid JSON"),
    "header_not_object": (lambda: mtake_head(b"[]"), "the take's header is not a JSON object"),
    "header_claims_huge": (lambda: mtake._HEAD.pack(mtake.MAGIC, mtake.VERSION, 0xFFFFFFFF),
                           "the take's header claims 4,294,967,295 bytes"),
    "bad_version": (lambda: mtake._HEAD.pack(mtake.MAGIC, 9, 0) + b"\0" * 4, ".mtake version 9 is not supported"),
    "no_magic": (lambda: b"\0" * 64, "not a .mtake file"),
}


def frames_mtake() -> bytes:
    """A valid take of three frames: what a rig is read for."""
    data = b"".join(encode_frame(Frame.from_codes(n, 1000 * n, np.full((2, 3, 2), 100 + n))) for n in range(3))
    return mtake_head(GOOD_HEAD) + mtake._record(mtake.FRAMES, data)


def fixtures() -> dict[str, bytes]:
    out = {f"{name}.npz": make() for name, (make, _) in NPZ_CASES.items()}
    out |= {f"{name}.mtake": make() for name, (make, _) in MTAKE_CASES.items()}
    out["valid.npz"] = npz(take_members())
    out["frames.mtake"] = frames_mtake()
    return out


# -- running the command line -------------------------------------------------------------------


@contextmanager
def hang_guard(seconds: int = GUARD_SECONDS) -> Iterator[None]:
    """SIGALRM interrupts a blocking open() or read(), so a hang fails the test instead of stalling it."""
    def alarm(*_: object) -> None:
        raise TimeoutError(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def run_here(capsys: pytest.CaptureFixture[str], cwd: Path, *argv: str) -> tuple[int, str]:
    """`marionette ARGV...` in this process, in `cwd`: its exit code and stderr."""
    old = os.getcwd()
    os.chdir(cwd)
    try:
        with hang_guard():
            code = main(list(argv))
    finally:
        os.chdir(old)
    return code, capsys.readouterr().err


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def run_limited(cwd: Path, *argv: str) -> tuple[int, str]:
    """`marionette ARGV...` in a subprocess under RLIMIT_AS = 1 GB and a 10 s guard."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-m", "marionette_lang", *argv], cwd=cwd, capture_output=True, text=True,
                          timeout=GUARD_SECONDS * 3, preexec_fn=_limits, env=env)  # start-up alone is seconds
    return done.returncode, done.stderr


def refused(code: int, err: str, *, located: bool = True, says: str = "") -> None:
    assert code == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert (LOCATED if located else ANY_ERROR).search(err), err
    assert says in err, err


def scene(folder: Path, take: str, tracked: bool = False, rig: str = "rig.json") -> Path:
    path = folder / "scene.mar"
    path.write_text(TRACKED_SCENE.format(take=take, rig=rig) if tracked else TAKE_SCENE.format(take=take))
    if tracked and not (folder / "rig.json").exists():
        save_rig(folder / "rig.json", default_rig())
    return path


# -- the fixtures -------------------------------------------------------------------------------


def test_the_fixtures_are_what_the_crafting_code_makes() -> None:
    for name, data in fixtures().items():
        assert (FIXTURES / name).read_bytes() == data, f"{name}: run `python tests/test_hostile_inputs.py`"


def test_the_valid_fixtures_are_accepted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """So each crafted file fails for what was changed in it, not for the rest."""
    (tmp_path / "t.npz").write_bytes((FIXTURES / "valid.npz").read_bytes())
    scene(tmp_path, "t.npz")
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    assert code == 0, err
    (tmp_path / "t.mtake").write_bytes((FIXTURES / "frames.mtake").read_bytes())
    assert mtake.read_mtake(tmp_path / "t.mtake").report.problem == ""


# -- .npz takes ---------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(NPZ_CASES))
def test_a_crafted_npz_take_is_e090(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "t.npz").write_bytes((FIXTURES / f"{name}.npz").read_bytes())
    scene(tmp_path, "t.npz")
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    refused(code, err, says=NPZ_CASES[name][1])
    assert "scene.mar:4:33: error[E090]: t.npz: " in err


@pytest.mark.parametrize("name", ["names_declared_huge", "names_declared_wide", "angles_declared_huge"])
def test_a_declared_size_is_refused_before_memory_is_allocated(name: str, tmp_path: Path) -> None:
    (tmp_path / "t.npz").write_bytes((FIXTURES / f"{name}.npz").read_bytes())
    scene(tmp_path, "t.npz")
    refused(*run_limited(tmp_path, "check", "scene.mar"), says=NPZ_CASES[name][1])


def test_a_20gb_sparse_npz_is_refused_by_its_size(tmp_path: Path) -> None:
    with open(tmp_path / "t.npz", "wb") as handle:
        handle.truncate(20 * 10**9)
    scene(tmp_path, "t.npz")
    refused(*run_limited(tmp_path, "check", "scene.mar"), says="more than the limit of 4,294,967,296")


# -- .mtake takes -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(MTAKE_CASES))
def test_a_crafted_mtake_is_e126(name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "t.mtake").write_bytes((FIXTURES / f"{name}.mtake").read_bytes())
    scene(tmp_path, "t.mtake", tracked=True)
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    refused(code, err, says=MTAKE_CASES[name][1])
    assert "scene.mar:9:33: error[E126]: take `t.mtake` via suit: " in err


@pytest.mark.parametrize("name", ["event_unknown_kind", "note_bad_json"])
def test_solve_and_calibrate_refuse_a_crafted_mtake(name: str, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "t.mtake").write_bytes((FIXTURES / f"{name}.mtake").read_bytes())
    scene(tmp_path, "other.mtake", tracked=True)
    source = (tmp_path / "scene.mar").read_text().replace(' take "other.mtake" via suit', "")
    (tmp_path / "scene.mar").write_text(source)
    code, err = run_here(capsys, tmp_path, "solve", "t.mtake", "--tracker", "suit", "scene.mar", "-o", "out.npz")
    refused(code, err, located=False, says=MTAKE_CASES[name][1])
    code, err = run_here(capsys, tmp_path, "calibrate", "t.mtake", "-o", "rig2.json")
    refused(code, err, located=False, says=MTAKE_CASES[name][1])
    assert not (tmp_path / "out.npz").exists() and not (tmp_path / "rig2.json").exists()


def test_a_20gb_sparse_mtake_is_streamed_not_read_whole(tmp_path: Path) -> None:
    """A valid header, then 20 GB of hole: refused by its size, where reading it whole was a MemoryError."""
    path = tmp_path / "t.mtake"
    path.write_bytes(mtake_head(GOOD_HEAD))
    with open(path, "r+b") as handle:
        handle.truncate(20 * 10**9)
    scene(tmp_path, "t.mtake", tracked=True)
    refused(*run_limited(tmp_path, "check", "scene.mar"), says="more than the limit of 17,179,869,184")


def test_a_2gb_sparse_mtake_under_the_cap_is_read_record_by_record(tmp_path: Path) -> None:
    """Under the size cap the reader streams: the hole is one damaged record, and nothing is read whole."""
    path = tmp_path / "t.mtake"
    path.write_bytes(frames_mtake())
    with open(path, "r+b") as handle:
        handle.truncate(2 * 10**9)
    scene(tmp_path, "t.mtake", tracked=True)
    code, err = run_limited(tmp_path, "check", "scene.mar")
    assert code in (0, 1) and "Traceback" not in err, err  # three frames and damage: a result or a diagnostic
    assert "claims 0 bytes: damaged" in err or LOCATED.search(err), err


# -- paths that are not regular files -----------------------------------------------------------

SPECIALS = ("fifo", "zero", "folder", "null")


def special(path: Path, kind: str) -> None:
    """Make `path` a FIFO, a symbolic link to /dev/zero or /dev/null (devices), or a folder."""
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "zero":
        path.symlink_to("/dev/zero")
    elif kind == "null":
        path.symlink_to("/dev/null")
    else:
        path.mkdir()


WHY = {"fifo": "it is a FIFO", "zero": "it is a device", "null": "it is a device", "folder": "it is a folder"}


@pytest.mark.parametrize("kind", SPECIALS)
def test_a_take_that_is_not_a_regular_file(kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    special(tmp_path / "t.npz", kind)
    scene(tmp_path, "t.npz")
    refused(*run_here(capsys, tmp_path, "check", "scene.mar"), says=f"error[E090]: t.npz: {WHY[kind]}")


@pytest.mark.parametrize("kind", SPECIALS)
def test_an_mtake_that_is_not_a_regular_file(kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    special(tmp_path / "t.mtake", kind)
    scene(tmp_path, "t.mtake", tracked=True)
    refused(*run_here(capsys, tmp_path, "check", "scene.mar"), says=WHY[kind])


@pytest.mark.parametrize("kind", SPECIALS)
def test_a_calibration_that_is_not_a_regular_file(kind: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "t.mtake").write_bytes(frames_mtake())
    special(tmp_path / "cal.json", kind)
    scene(tmp_path, "t.mtake", tracked=True, rig="cal.json")
    refused(*run_here(capsys, tmp_path, "check", "scene.mar"), says=f"cal.json: cannot read ({WHY[kind]}")


def test_a_calibration_that_is_not_utf8(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "t.mtake").write_bytes(frames_mtake())
    (tmp_path / "cal.json").write_bytes(b"\xff\xfe{}")
    scene(tmp_path, "t.mtake", tracked=True, rig="cal.json")
    refused(*run_here(capsys, tmp_path, "check", "scene.mar"), says="cal.json: not UTF-8 text")


@pytest.mark.parametrize("kind", SPECIALS)
def test_a_source_that_is_not_a_regular_file(kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    special(tmp_path / "lib.mar", kind)
    (tmp_path / "main.mar").write_text('use "lib.mar"\n')
    code, err = run_here(capsys, tmp_path, "check", "main.mar", "--allow-outside-root")  # /dev is outside
    refused(code, err, says="main.mar:1:1: error[E010]: cannot read `")  # named as resolved: /dev/zero
    assert f"`: {WHY[kind]}" in err, err
    code, err = run_here(capsys, tmp_path, "check", "lib.mar")  # the compiled file itself: named, not located
    refused(code, err, located=False, says="error[E010]: cannot read `")
    assert f"`: {WHY[kind]}" in err, err


@pytest.mark.parametrize("role", ["take", "mtake", "calibration", "source"])
def test_a_fifo_or_dev_zero_costs_neither_a_hang_nor_memory(role: str, tmp_path: Path) -> None:
    """The issue's reproducers as they were seen: in a subprocess, under 1 GB, within the guard."""
    for kind in ("fifo", "zero"):
        folder = tmp_path / kind
        folder.mkdir()
        if role == "take":
            special(folder / "t.npz", kind)
            scene(folder, "t.npz")
        elif role == "mtake":
            special(folder / "t.mtake", kind)
            scene(folder, "t.mtake", tracked=True)
        elif role == "calibration":
            (folder / "t.mtake").write_bytes(frames_mtake())
            special(folder / "cal.json", kind)
            scene(folder, "t.mtake", tracked=True, rig="cal.json")
        else:
            special(folder / "lib.mar", kind)
            (folder / "scene.mar").write_text('use "lib.mar"\n')
        refused(*run_limited(folder, "check", "scene.mar", "--allow-outside-root"), says=WHY[kind])


def test_a_20gb_sparse_source_is_refused_by_its_size(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with open(tmp_path / "big.mar", "wb") as handle:
        handle.truncate(20 * 10**9)
    (tmp_path / "main.mar").write_text('use "big.mar"\n')
    refused(*run_here(capsys, tmp_path, "check", "main.mar"), says="`big.mar` is larger than 16777216 bytes")


# -- `use` paths the system refuses -------------------------------------------------------------


def test_a_nul_byte_in_a_use_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "main.mar").write_bytes(b'use "a\x00b.mar"\n')
    code, err = run_here(capsys, tmp_path, "check", "main.mar")
    refused(code, err, says="main.mar:1:1: error[E010]: cannot use `a\\x00b.mar`: the path holds a NUL byte")


@pytest.mark.parametrize("rel", ["a" * 300 + ".mar", "/".join(["d" * 200] * 25) + "/x.mar"])
def test_a_use_path_too_long_for_the_system(rel: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "main.mar").write_text(f'use "{rel}"\n')
    code, err = run_here(capsys, tmp_path, "check", "main.mar")
    refused(code, err, says="main.mar:1:1: error[E010]: cannot use")
    assert "more than the 255 a file name may have" in err or "more than the 4096 a path may have" in err


def test_a_use_path_through_a_symlink_loop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "loop.mar").symlink_to("loop.mar")
    (tmp_path / "main.mar").write_text('use "loop.mar"\n')
    code, err = run_here(capsys, tmp_path, "check", "main.mar")
    refused(code, err, says="main.mar:1:1: error[E010]: cannot use `loop.mar`: its symbolic links loop")
    code, err = run_here(capsys, tmp_path, "check", "loop.mar")
    refused(code, err, located=False, says="error[E010]: cannot read `loop.mar`: its symbolic links loop")


LONG = "a" * 300


@pytest.mark.parametrize("label", ["a\x00b.npz", LONG + ".npz"])
def test_a_take_path_the_system_refuses(label: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "scene.mar").write_bytes(TAKE_SCENE.format(take=label).encode())
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    refused(code, err, says="scene.mar:4:33: error[E090]: ")
    assert "the path holds a NUL byte" in err or "more than the 255 a file name may have" in err, err


@pytest.mark.parametrize("label", ["a\x00b.mtake", LONG + ".mtake"])
def test_a_recording_path_the_system_refuses(label: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scene(tmp_path, label, tracked=True)
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    refused(code, err, says="scene.mar:9:33: error[E126]: ")
    assert "the path holds a NUL byte" in err or "more than the 255 a file name may have" in err, err


def test_a_calibration_path_the_system_refuses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "t.mtake").write_bytes(frames_mtake())
    scene(tmp_path, "t.mtake", tracked=True, rig=LONG + ".json")
    refused(*run_here(capsys, tmp_path, "check", "scene.mar"), says="more than the 255 a file name may have")


@pytest.mark.parametrize("argv", [("check", LONG + ".mar"), ("fmt", LONG + ".mar"), ("import", "bvh", LONG + ".bvh"),
                                  ("import", "c3d", LONG + ".c3d"), ("import", "bvh", "x.bvh", "-o", LONG + ".mar")])
def test_a_command_line_path_too_long(argv: tuple[str, ...], tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    refused(*run_here(capsys, tmp_path, *argv), located=False, says="more than the 255 a file name may have")


# -- interchange inputs -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", SPECIALS)
@pytest.mark.parametrize("what", ["bvh", "c3d"])
def test_an_import_source_that_is_not_a_regular_file(what: str, kind: str, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    special(tmp_path / f"in.{what}", kind)
    code, err = run_here(capsys, tmp_path, "import", what, f"in.{what}")
    refused(code, err, located=False, says=f"error[E100]: cannot read `in.{what}`: {WHY[kind]}")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"in.{what}"]  # nothing written


# -- fmt ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["fifo", "zero", "null"])
def test_fmt_of_a_file_that_is_not_regular(kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    special(tmp_path / "x.mar", kind)
    refused(*run_here(capsys, tmp_path, "fmt", "x.mar"), located=False, says=f"cannot read `x.mar`: {WHY[kind]}")


def test_fmt_in_a_read_only_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    (folder / "a.mar").write_text("class  a { segment s parent root length 1cm }\n")
    (folder / "b.mar").write_text("class b { segment s parent root length 1cm }\n")
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    folder.chmod(0o555)
    try:
        if os.access(folder, os.W_OK):
            pytest.skip("running as a user who can write into read-only folders")
        code, err = run_here(capsys, tmp_path, "fmt", "ro")
    finally:
        folder.chmod(0o755)
    refused(code, err, located=False, says="error[E061]: cannot write `ro/a.mar`: Permission denied")
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before


def test_fmt_when_the_write_fails(tmp_path: Path) -> None:
    """What a read-only folder does for a user who is not root, for anyone: the file size limit makes
    the write fail (EFBIG) in a subprocess, and fmt reports it as E061 and writes nothing."""
    (tmp_path / "a.mar").write_text("class  a { segment s parent root length 1cm }\n")
    before = (tmp_path / "a.mar").read_bytes()

    def small_files() -> None:
        _limits()
        resource.setrlimit(resource.RLIMIT_FSIZE, (16, 16))

    done = subprocess.run([sys.executable, "-m", "marionette_lang", "fmt", "a.mar"], cwd=tmp_path, text=True,
                          capture_output=True, timeout=GUARD_SECONDS * 3, preexec_fn=small_files)
    refused(done.returncode, done.stderr, located=False, says="error[E061]: cannot write `a.mar`: File too large")
    assert (tmp_path / "a.mar").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mar"]  # no temporary file left



# -- fields of the wrong type, nesting and damage the readers' libraries choke on (fuzzing, issue 13) --
# Each case is one the seeded fuzz run found (tests/fixtures/fuzz/): an exit 3 until its reader checked it.


def mtake_with(header: bytes = GOOD_HEAD, *records: bytes) -> bytes:
    return mtake_head(header) + b"".join(records)


# name -> (the take's bytes, what the message must say)
MTAKE_FIELD_CASES: dict[str, tuple[Callable[[], bytes], str]] = {
    "event_kind_a_list": (lambda: mtake_with(GOOD_HEAD, event(kind=[])), "'kind' is a list, of the wrong type"),
    "event_kind_an_object": (lambda: mtake_with(GOOD_HEAD, event(kind={"a": 1})),
                             "'kind' is an object, of the wrong type"),
    "event_count_a_float": (lambda: mtake_with(GOOD_HEAD, event(count=1.5)), "'count' is 1.5, of the wrong type"),
    "event_message_a_number": (lambda: mtake_with(GOOD_HEAD, event(message=7)), "'message' is 7, of the wrong type"),
    "event_frame_number_true": (lambda: mtake_with(GOOD_HEAD, event(frame_number=True)),
                                "'frame_number' is True, of the wrong type"),
    "note_time_a_list": (lambda: mtake_with(GOOD_HEAD, mtake._record(mtake.NOTE, b'{"what": "stopped", "time": []}')),
                         "the note record at byte 61: 'time' is a list, of the wrong type"),
    "note_without_what": (lambda: mtake_with(GOOD_HEAD, mtake._record(mtake.NOTE, b'{"time": 1.0}')),
                          "the note record at byte 61 has no 'what'"),
    "header_rate_a_list": (lambda: mtake_with(json.dumps({"rate": [120]}).encode()),
                           "the take's header: 'rate' is a list, of the wrong type"),
    "header_rate_text": (lambda: mtake_with(json.dumps({"rate": "120"}).encode()),
                         "the take's header: 'rate' is '120', of the wrong type"),
    "header_rate_nan": (lambda: mtake_with(b'{"rate": NaN}'), "the take's header: 'rate' is nan, of the wrong type"),
}


@pytest.mark.parametrize("name", sorted(MTAKE_FIELD_CASES))
def test_an_mtake_record_field_of_the_wrong_type_is_e126(name: str, tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    """A record whose CRC holds but whose field is a list, an object, text or a float where the recorder
    writes something else: `e.get("kind") not in kinds` was `TypeError: unhashable type: 'list'`."""
    make, says = MTAKE_FIELD_CASES[name]
    (tmp_path / "t.mtake").write_bytes(make())
    scene(tmp_path, "t.mtake", tracked=True)
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    refused(code, err, says=says)
    assert "scene.mar:9:33: error[E126]: take `t.mtake` via suit: t.mtake: " in err, err
    with pytest.raises(mtake.MtakeError, match=re.escape(says)):
        mtake.read_mtake(tmp_path / "t.mtake")


def test_an_mtake_with_every_record_kind_reads_back_as_written(tmp_path: Path) -> None:
    """What the writer and the recorder store passes the field checks: header extras, each note's details."""
    from marionette_lang.tracking.wire.protocol import DecodeEvent, EventKind

    events = [DecodeEvent(EventKind.LOST, 10, 3, 2, "2 frames lost", "check the cable"),
              DecodeEvent(EventKind.GARBAGE, 0, None, 5, "5 bytes of garbage")]
    header = {"rate": 120.0, "port": "loop://", "baud": 921600, "tracker": "suit", "start_time": 1.5,
              "extra": [1, {"a": None}]}
    with mtake.MtakeWriter(tmp_path / "t.mtake", header) as w:
        w.write_frames(frames_mtake()[len(mtake_head(GOOD_HEAD)) + 5:-4])
        for e in events:
            w.write_event(e)
        w.write_note("disconnected", at_byte=12, message="gone")
        w.write_note("reconnected", at_byte=12, after_seconds=0.5)
        w.write_note("stopped", stats={"bytes": 1}, reconnects=1, samples=3, unseen=0)
    take = mtake.read_mtake(tmp_path / "t.mtake")
    assert take.events == events and take.report.problem == "" and len(take.frames) == 3
    assert [n["what"] for n in take.notes] == ["disconnected", "reconnected", "stopped"]
    assert take.header["extra"] == [1, {"a": None}] and take.header["rate"] == 120.0


def _rig_doc() -> dict[str, object]:
    from marionette_lang.tracking.optics.camera import to_json

    return json.loads(to_json(default_rig()))


def _lut(du: object) -> dict[str, object]:
    return {"nodes": 2, "du": du, "dv": [[0.0, 0.0], [0.0, 0.0]]}


@pytest.mark.parametrize(("edit", "says"), [
    (lambda d: d.update(cameras=[[[[]]]]), "camera 0: expected an object, got a list of 1"),
    (lambda d: d["cameras"][0].update(name=5), "camera 0: 'name' must be text, got 5"),
    (lambda d: d["cameras"][0].update(focal="3600"), "camera 0: focal must be a number, got '3600'"),
    (lambda d: d["cameras"][0].update(focal=True), "camera 0: focal must be a number, got True"),
    (lambda d: d["cameras"][0].update(focal=10**400), "camera 0: focal is too large: an integer of some 401 digits"),
    (lambda d: d["cameras"][1].update(position=[0.0, {}, 1.0]), "camera 1: a list's item must be a number, got an "),
    (lambda d: d["cameras"][1].update(principal=[[1.0] * 100000] * 2), "camera 1: a list's item must be a number"),
    (lambda d: d["cameras"][0].update(distortion=[0.0] * 100000),
     "camera 0: expected a list of 4 numbers, got a list of 100000"),
    (lambda d: [c.update(rms=0.1, lut=_lut([["0", "0"], ["0", "0"]])) for c in d["cameras"]],
     "camera 0: lut du must hold only numbers"),
    (lambda d: [c.update(rms=0.1, lut=_lut([[0, None], [0, 0]])) for c in d["cameras"]],
     "camera 0: lut du must hold only numbers"),
    (lambda d: [c.update(rms=0.1, lut={**_lut([[0, 0], [0, 0]]), "nodes": 1e999}) for c in d["cameras"]],
     "camera 0: lut needs a whole number of nodes (2..1025), got inf"),
    (lambda d: [c.update(rms=[0.1], lut=_lut([[0, 0], [0, 0]])) for c in d["cameras"]],
     "camera 0: rms must be a number, got a list of 1"),
])
def test_a_rig_entry_of_the_wrong_type_is_a_rig_error(edit: Callable[[dict[str, object]], object],
                                                      says: str) -> None:
    """Every entry's type is checked before it is used: text is not read as a number, and nothing is
    repr'd whole into the message."""
    from marionette_lang.tracking.optics.camera import RigError, from_json

    doc = _rig_doc()
    edit(doc)
    with pytest.raises(RigError) as caught:
        from_json(json.dumps(doc), "cal.json")
    assert str(caught.value).startswith(f"cal.json: {says}"), caught.value
    assert len(str(caught.value)) < 300


def test_a_calibrated_rig_with_integer_entries_still_loads() -> None:
    """Numbers written as integers by hand (a LUT of zeros, a focal of 3600) are numbers."""
    from marionette_lang.tracking.optics.camera import from_json

    doc = _rig_doc()
    for camera in doc["cameras"]:  # type: ignore[union-attr]
        camera.update(focal=3600, rms=0, lut=_lut([[0, 0], [0, 0]]))
    rig = from_json(json.dumps(doc))
    assert rig.cameras[0].focal == 3600.0 and rig.rms == (0.0, 0.0) and rig.luts[0].du.dtype == np.float64


@pytest.mark.parametrize("command", ["check", "solve"])
def test_a_rig_nested_100000_deep(command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """"cameras" nested 100,000 deep: json.loads' RecursionError, now a located E126 (and solve's error)."""
    (tmp_path / "t.mtake").write_bytes(frames_mtake())
    (tmp_path / "cal.json").write_text('{"format": "marionette-rig", "version": 1, "sensor_max": 4095, "cameras": '
                                       + "[" * 100_000 + "]" * 100_000 + "}")
    scene(tmp_path, "t.mtake", tracked=True, rig="cal.json")
    if command == "check":
        code, err = run_here(capsys, tmp_path, "check", "scene.mar")
        refused(code, err, says="scene.mar:9:33: error[E126]: take `t.mtake` via suit: tracker `suit`: cal.json: "
                                "not JSON that can be read (its lists or objects nest too deeply)")
    else:
        code, err = run_here(capsys, tmp_path, "solve", "t.mtake", "--tracker", "suit", "scene.mar", "-o", "out.npz")
        refused(code, err, located=False, says="cal.json: not JSON that can be read (its lists or objects nest")
        assert not (tmp_path / "out.npz").exists()


def _written_c3d() -> bytes:
    """A float C3D of 2 markers over 3 frames, written by the c3d package."""
    import warnings

    import c3d

    writer = c3d.Writer(point_rate=50.0, point_scale=-1.0, point_units="mm  ")
    for f in range(3):
        pts = np.zeros((2, 5), np.float32)
        pts[:, :3], pts[:, 3] = f + 1.0, 1.0
        writer.add_frames([(pts, np.array([[]]))])
    writer.set_point_labels(["A", "B"])
    out = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        writer.write(out)
    return out.getvalue()


def _c3d_parameters(data: bytes) -> dict[str, int]:
    """Where each GROUP:NAME parameter's entry starts after its name and offset word (its element
    size byte, then its dimension count, dimensions and data), walking the parameter section."""
    at, groups, found = (data[0] - 1) * 512 + 4, {}, {}
    while True:
        chars, group = struct.unpack_from("bb", data, at)
        if chars == 0 or group == 0:
            break
        name, step_at = data[at + 2:at + 2 + abs(chars)].decode(), at + 2 + abs(chars)
        (step,) = struct.unpack_from("<h", data, step_at)
        if group < 0:
            groups[-group] = name
        else:
            found[(group, name)] = step_at + 2
        if step == 0:
            break
        at = step_at + step
    return {f"{groups[g]}:{n}": where for (g, n), where in found.items()}


def _c3d_edit(data: bytes, param: str, offset: int, new: bytes) -> bytes:
    at = (_c3d_parameters(data)[param] if param else (data[0] - 1) * 512) + offset
    return data[:at] + new + data[at + len(new):]


# name -> (the damage, what the c3d package raises reading it, what the diagnostic says)
C3D_DAMAGE: dict[str, tuple[Callable[[bytes], bytes], type[BaseException], str]] = {
    "start_frame_beyond_uint16": (  # ACTUAL_START_FIELD 301,985,280, ACTUAL_END_FIELD 0: the header's uint16 last
        lambda d: _c3d_edit(_c3d_edit(d, "TRIAL:ACTUAL_START_FIELD", 3, struct.pack("<HH", 0, 4608)),
                            "TRIAL:ACTUAL_END_FIELD", 3, struct.pack("<HH", 0, 0)),
        OverflowError, "error[E117]: -301,985,276 frames (first 301985280, last 3) is outside 1..10,000,000"),
    "unknown_processor_type": (
        lambda d: _c3d_edit(d, "", 3, b"\x53"), UnboundLocalError,
        "error[E115]: not a readable C3D file: its processor type 83 is not Intel (84), DEC (85) or MIPS (86)"),
}


# Damage to what the points do not need, on which the c3d package raises but which the import reads past
# (docs/interchange.md): a scalar analog scale (as ezc3d writes it), a GEN_SCALE of no bytes, and a start
# field the reader cannot shape (the header's first frame stands in, as for Theia3D's [2, 1]).
C3D_READ_PAST: dict[str, tuple[Callable[[bytes], bytes], type[BaseException]]] = {
    "start_field_without_dimensions": (lambda d: _c3d_edit(d, "TRIAL:ACTUAL_START_FIELD", 1, b"\0"), AssertionError),
    "analog_scale_without_dimensions": (lambda d: _c3d_edit(d, "ANALOG:SCALE", 1, b"\0"), AssertionError),
    "gen_scale_of_no_bytes": (lambda d: _c3d_edit(d, "ANALOG:GEN_SCALE", 0, b"\0"), ValueError),
}


@pytest.mark.parametrize("name", sorted(C3D_READ_PAST))
def test_a_c3d_damaged_where_points_do_not_look_reads(name: str, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The c3d package itself raises on these (shown first, so the case stays a real one); the import
    gives the same take as for the undamaged file."""
    import warnings

    import c3d

    damage, raises = C3D_READ_PAST[name]
    good = _written_c3d()
    data = damage(good)
    with pytest.raises(raises), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(io.BytesIO(data))
        assert reader.frame_count > 0
        assert list(reader.read_frames())
    (tmp_path / "in.c3d").write_bytes(data)
    (tmp_path / "good.c3d").write_bytes(good)
    assert run_here(capsys, tmp_path, "import", "c3d", "in.c3d")[0] == 0
    assert run_here(capsys, tmp_path, "import", "c3d", "good.c3d")[0] == 0
    got, want = load_take(tmp_path / "in.npz"), load_take(tmp_path / "good.npz")
    assert got.names == want.names and got.points is not None and want.points is not None
    np.testing.assert_array_equal(got.points, want.points)


@pytest.mark.parametrize("name", sorted(C3D_DAMAGE))
def test_a_c3d_the_reader_fails_on_is_e115_or_e117(name: str, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """Damage that makes the c3d package itself raise (shown first, so the case stays a real one) ends
    in a diagnostic naming the file, with nothing written."""
    import warnings

    import c3d

    damage, raises, says = C3D_DAMAGE[name]
    data = damage(_written_c3d())
    with pytest.raises(raises), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(io.BytesIO(data))
        assert reader.frame_count > 0
        assert list(reader.read_frames())
    (tmp_path / "in.c3d").write_bytes(data)
    code, err = run_here(capsys, tmp_path, "import", "c3d", "in.c3d")
    refused(code, err, located=False, says=f"in.c3d:1:1: {says}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.c3d"]


def test_the_undamaged_c3d_still_imports(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "in.c3d").write_bytes(_written_c3d())
    code, err = run_here(capsys, tmp_path, "import", "c3d", "in.c3d")
    assert code == 0, err
    from marionette_lang.core.take import load_take

    take = load_take(tmp_path / "in.npz")
    assert take.names == ("A", "B") and take.points is not None and take.points.shape == (3, 2, 3)


def test_an_npy_header_with_a_flipped_brace_is_e090(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """numpy's header parser falls back to tokenizing a header that is not a literal: an unclosed '{'
    is then tokenize.TokenError, which is not a ValueError or SyntaxError."""
    version = npy(np.array(1))
    (tmp_path / "t.npz").write_bytes(with_members(version=version.replace(b"}", b" ", 1)))
    scene(tmp_path, "t.npz")
    code, err = run_here(capsys, tmp_path, "check", "scene.mar")
    refused(code, err, says="scene.mar:4:33: error[E090]: t.npz: member 'version' is not a readable .npy array "
                            "(EOF in multi-line statement in its header)")

if __name__ == "__main__":
    FIXTURES.mkdir(parents=True, exist_ok=True)
    for fixture, content in fixtures().items():
        (FIXTURES / fixture).write_bytes(content)
    print(f"wrote {len(fixtures())} files to {FIXTURES}")
