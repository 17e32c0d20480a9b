"""Budgets checked before the work, from declared sizes alone, and costs linear in the source (issue 13).

Each reproducer of the issue runs through the real `marionette` command in a child process held to
1 GB of address space, with a generous hang guard: it must end in exit 1 with a located
diagnostic, and write nothing. Speed itself is bench row (13a)'s business (bench/linear.py).
"""

from __future__ import annotations

import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from bench.linear import keys, poses, segments
from marionette_lang.compiler import budget, compile_file
from marionette_lang.core.diagnostics import SHOWN, Diagnostic, Diagnostics, Span, render
from marionette_lang.runtime.skeleton import skeleton

LIMIT = 1024**3  # RLIMIT_AS for the child: the "under 1 GB"
GUARD = 20.0  # seconds: a hang guard, not a speed claim


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT, LIMIT))


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "marionette_lang", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=GUARD, preexec_fn=_limit, check=False)


def located(err: str, code: str, name: str, line: int) -> None:
    """`name:line:col: error[code]` with the source line and a caret under it."""
    assert re.search(rf"^{re.escape(name)}:{line}:\d+: error\[{code}\]", err, re.M), err[:2000]
    assert re.search(rf"^ *{line} \| .*\n *\^+", err, re.M), err[:2000]
    assert "Traceback" not in err


KEYS = """use std.human
script s for human {
  key rest then 1000000000
  key rest
}
scene big {
  figure ada : female_50 { play s from 0 }
}
"""

TRACK = """use std.human
script s for human {
  key rest
  track left_arm {
    at 0 x 0deg
    at 1000000000 x 10deg
  }
}
scene big {
  figure ada : female_50 { play s from 0 }
}
"""

RATES = """use std.human
script s for human {
  fps 0.001fps
  key rest then 10
  key rest
}
scene big {
  fps 100000fps
  figure ada : female_50 { play s from 0 }
}
"""


def clouds(figures: int, points: int | None) -> str:
    style = f"  style cloud {{ points {points} }}\n" if points is not None else ""
    return ("use std.human\nscene s {\n  frames 0..1\n" + style
            + "".join(f"  figure f{i} : female_50 {{ }}\n" for i in range(figures)) + "}\n")


def chain(depth: int) -> str:
    segs = "".join(f"  segment s{i} parent {f's{i - 1}' if i else 'root'} length 1cm\n" for i in range(depth))
    return "class chain {\n" + segs + "}\nscene s {\n  figure c : chain { }\n}\n"


@pytest.mark.parametrize(("name", "text", "code", "line"), [
    ("keys", KEYS, "E052", 7),  # on the play that runs longest: the scene has no `frames`
    ("track", TRACK, "E052", 10),
    ("rates", RATES, "E052", 9),
    ("clouds", clouds(20, 5_000_000), "E071", 2),  # exit 0 at 5.9 GB before
    ("figures", clouds(10_000, None), "E071", 2),  # MemoryError, exit 3 before
    ("chain", chain(20_000), "E052", 20_004),  # 5.5 GB and a 574 MB .usdc before
])
def test_a_scene_over_its_budget_is_refused_before_the_work(tmp_path: Path, name: str, text: str, code: str,
                                                            line: int) -> None:
    (tmp_path / f"{name}.mar").write_text(text, encoding="utf-8")
    for args in (["check", f"{name}.mar"], ["compile", f"{name}.mar", "-o", "out.usdc"]):
        done = run(args, tmp_path)
        assert done.returncode == 1, done.stderr[-3000:]
        located(done.stderr, code, f"{name}.mar", line)
    assert not (tmp_path / "out.usdc").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{name}.mar"]


def test_frames_a_scene_declares_are_the_frames_budgeted(tmp_path: Path) -> None:
    """With `frames`, the budget counts those frames, however long the play: the error is on `frames`."""
    text = KEYS.replace("scene big {\n", "scene big {\n  frames 0..99999999\n")
    (tmp_path / "f.mar").write_text(text, encoding="utf-8")
    done = run(["check", "f.mar"], tmp_path)
    assert done.returncode == 1
    located(done.stderr, "E052", "f.mar", 7)
    assert "100000000 frames x 27 joints" in done.stderr and "shorten `frames`" in done.stderr


def test_a_long_play_within_the_budget_is_sampled_and_checked(tmp_path: Path) -> None:
    """Refusing early must not refuse what fits: 100,000 inbetweens are about 1 GB of arrays, under
    the 2 GiB budget, so every frame is still sampled for its limits and the file checks."""
    (tmp_path / "fits.mar").write_text(KEYS.replace("1000000000", "100000"), encoding="utf-8")
    done = run(["check", "fits.mar"], tmp_path)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("lines", [1_000, 8_000])
def test_a_pose_of_repeated_lines_is_reported_in_linear_time(tmp_path: Path, lines: int) -> None:
    """Each repeat is E031; printing them no longer splits the file once per error."""
    (tmp_path / "rep.mar").write_text("use std.human\npose p for human {\n" + "  left_arm x 10deg\n" * lines + "}\n",
                                      encoding="utf-8")
    done = run(["check", "rep.mar"], tmp_path)
    assert done.returncode == 1
    assert done.stderr.count("error[E031]") == lines - 1
    located(done.stderr, "E031", "rep.mar", lines + 2)


def test_a_one_megabyte_line_of_errors_prints_a_window_of_it(tmp_path: Path) -> None:
    """55,000 errors on one 1 MB line: each shows at most 240 characters of it around its caret."""
    n = 1_000_000 // 18
    (tmp_path / "line.mar").write_text("use std.human\npose p for human { " + "; ".join(["left_arm x 10deg"] * n)
                                       + " }\n", encoding="utf-8")
    done = run(["check", "line.mar"], tmp_path)
    assert done.returncode == 1
    assert done.stderr.count("error[E031]") == n - 1
    assert max(len(line) for line in done.stderr.splitlines()) < 400
    located(done.stderr, "E031", "line.mar", 2)


def test_the_window_keeps_the_caret_under_its_span() -> None:
    text = "x" * 1000 + "BAD" + "y" * 1000
    shown = render(Diagnostic("error", "E031", "m", Span("f.mar", 1, 1001, 1, 1004)), {"f.mar": text}, shown=SHOWN)
    _, src, caret = shown.split("\n")
    at = caret.index("^")
    assert src[at:at + 3] == "BAD" and caret[at:] == "^^^"
    assert src.startswith("   1 | ...") and src.endswith("...")
    short = render(Diagnostic("error", "E031", "m", Span("f.mar", 1, 3, 1, 6)), {"f.mar": "a\tBAD c"}, shown=SHOWN)
    assert short.split("\n")[1:] == ["   1 | a BAD c", "         ^^^"]  # a short line, as before


@pytest.mark.parametrize("make", [poses, keys, segments])
def test_generated_sources_at_100x_check_and_format(tmp_path: Path, make) -> None:  # type: ignore[no-untyped-def]
    """The bench row's generators at 100x the 1x size of the examples: they check and format
    cleanly within the guard (their growth is timed in bench row 13a)."""
    size = {"poses": 3_000, "keys": 10_000, "segments": 10_000}[make.__name__]
    (tmp_path / "big.mar").write_text(make(size), encoding="utf-8")
    done = run(["check", "big.mar"], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    done = run(["fmt", "--check", "big.mar"], tmp_path)
    assert done.returncode in (0, 1) and "Traceback" not in done.stderr, done.stderr[-2000:]


def test_path_characters_are_those_of_the_skeleton(tmp_path: Path) -> None:
    """The joint-path estimate counts exactly the characters USD is given, without building them."""
    (tmp_path / "b.mar").write_text("use std.human\nuse std.spider\n" + chain(50), encoding="utf-8")
    diags = Diagnostics()
    bodies = compile_file(tmp_path / "b.mar", diags).bodies
    assert not diags.errors, [diags.render(d) for d in diags.items]
    for name in ("female_50", "tarantula", "chain"):
        body = bodies.get(name)
        assert body is not None
        assert budget.path_chars(body) == sum(len(p) for p in skeleton(body).paths)
        assert budget.joint_count(body) == len(skeleton(body).paths)


def test_clouds_count_in_the_memory_budget(tmp_path: Path) -> None:
    """Clouds within the points cap but over the memory budget: E052 on the scene, before sampling."""
    (tmp_path / "c.mar").write_text(clouds(4, 1_000_000), encoding="utf-8")
    done = run(["check", "c.mar", "--memory-budget", str(512 * 1024**2)], tmp_path)
    assert done.returncode == 1, done.stderr[-2000:]
    located(done.stderr, "E052", "c.mar", 2)
    assert "4,000,000 cloud points over 4 figures" in done.stderr
    assert run(["check", "c.mar"], tmp_path).returncode == 0  # 1.04 GB: within the default 2 GiB


def _compile(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """`marionette compile` with no address-space limit: pxr's writer maps more than 1 GB."""
    return subprocess.run([sys.executable, "-m", "marionette_lang", "compile", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120, check=False)


@pytest.mark.parametrize("example", ["walk", "duet", "wave", "spider"])
def test_the_output_estimate_bounds_the_written_file(tmp_path: Path, example: str) -> None:
    """`budget.output_bytes` is an upper bound on what compile writes, text or binary, baked or not,
    and not a wild one (within 6x)."""
    from marionette_lang.compiler import compile_path

    source = Path(__file__).resolve().parent.parent / "examples" / f"{example}.mar"
    program = compile_path(source, Diagnostics())
    assert program is not None
    scene = program.scenes[0]
    for suffix in (".usda", ".usdc"):
        for bake in (False, True):
            out = tmp_path / f"out{suffix}"
            done = _compile([str(source), "-o", str(out), *(["--bake"] if bake else [])], tmp_path)
            assert done.returncode == 0, done.stderr
            written, bound = out.stat().st_size, budget.output_bytes(scene, suffix == ".usda", bake)
            assert written <= bound, (suffix, bake, written, bound)
            # Not a wild bound either (within 6x), except for the baked crate of a scene whose segments
            # mostly keep still: crate stores a sample equal to an earlier one once, and each segment's
            # baked points are samples of their own prim (issue 15), so wave's and spider's still
            # segments cost next to nothing per frame (wave: 238 kB written, 4.7 MB bound).
            if not (bake and suffix == ".usdc" and example in ("wave", "spider")):
                assert bound <= 6 * written, (suffix, bake, written, bound)


def test_a_full_disk_is_refused_before_the_work(tmp_path: Path) -> None:
    """A 512 KiB tmpfs (mounted for the test: the suite runs as root, as CI does): compiling the
    walk there is E075 with the sizes, exit 1, and nothing written, not a half-written temporary."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=512k", "tmpfs", str(disk)],
                             capture_output=True, text=True, check=False)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.strip()}")
    try:
        source = Path(__file__).resolve().parent.parent / "examples" / "walk.mar"
        done = _compile([str(source), "-o", str(disk / "walk.usda")], tmp_path)
        assert done.returncode == 1, done.stderr
        assert re.search(r"error\[E075\]: cannot write `.*walk\.usda`: scene `\w+` needs up to [\d.]+ MiB there, "
                         r"and its disk has [\d.]+ KiB free", done.stderr), done.stderr
        assert list(disk.iterdir()) == []
        done = _compile([str(source), "-o", str(disk / "walk.usdc")], tmp_path)  # 325 KB: bound 640 KB
        assert done.returncode == 1 and "E075" in done.stderr
    finally:
        subprocess.run(["umount", str(disk)], check=True)
