"""The command line (SPEC section 7): commands, defaults and exit codes, run for real."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from marionette_lang.cli import main

ROOT = Path(__file__).resolve().parent.parent
WAVE = ROOT / "examples" / "wave.mar"

TWO_SCENES = """use std.human
scene one { frames 0..1; figure a : human {} }
scene two { frames 0..2; figure b : human {} }
"""


def test_python_dash_m_is_the_same_program(tmp_path: Path) -> None:
    out = tmp_path / "w.usda"
    run = subprocess.run([sys.executable, "-m", "marionette_lang", "compile", str(WAVE), "-o", str(out)],
                         capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    assert out.read_text().startswith("#usda 1.0")
    assert "wrote" in run.stderr


def test_default_output_is_beside_the_source(tmp_path: Path) -> None:
    src = tmp_path / "wave.mar"
    shutil.copy(WAVE, src)
    assert main(["compile", str(src)]) == 0
    assert (tmp_path / "wave.usda").is_file()


def test_check_is_quiet_on_good_files(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(WAVE), str(ROOT / "examples" / "duet.mar")]) == 0
    assert capsys.readouterr().err == ""


def test_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert main(["compile"]) == 2
    assert main(["compile", str(WAVE), "--bogus"]) == 2
    assert main(["compil", str(WAVE)]) == 2
    assert "did you mean `compile`" in capsys.readouterr().err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("marionette ")


@pytest.mark.parametrize(("out", "code"), [("w.obj", "E060"), ("missing/w.usda", "E061")])
def test_bad_outputs_fail_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str], out: str,
                                          code: str) -> None:
    assert main(["compile", str(WAVE), "-o", str(tmp_path / out)]) == 1
    assert f"error[{code}]" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_several_scenes_need_a_choice(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "two.mar"
    src.write_text(TWO_SCENES)
    assert main(["compile", str(src)]) == 1
    err = capsys.readouterr().err
    assert "error[E050]" in err and "--scene" in err and "one, two" in err
    assert main(["compile", str(src), "--scene", "two"]) == 0
    text = (tmp_path / "two.usda").read_text()
    assert 'defaultPrim = "two"' in text and "endTimeCode = 2" in text


@pytest.mark.parametrize("suffix", [".usdc", ".usd"])
def test_binary_outputs_are_crate_files(tmp_path: Path, suffix: str) -> None:
    out = tmp_path / f"w{suffix}"
    assert main(["compile", str(WAVE), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"PXR-USDC"
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary file left behind


def test_warnings_do_not_fail_the_compile(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = tmp_path / "w.mar"
    src.write_text("use std.human\nscript s for human { key rest then 3 }\n"
                   "scene w { figure a : human { play s from 0 } }\n")
    assert main(["compile", str(src)]) == 0
    err = capsys.readouterr().err
    assert f"{src}:2:36: warning[W001]" in err


@pytest.mark.parametrize("out", ["/proc/w.usda", "README.md/w.usda"])
def test_unwritable_outputs_fail_before_any_work(out: str, capsys: pytest.CaptureFixture[str]) -> None:
    # /proc refuses new files even to root; a file where a folder should be refuses them too.
    assert main(["compile", str(WAVE), "-o", str(ROOT / out) if not out.startswith("/") else out]) == 1
    err = capsys.readouterr().err
    assert "error[E061]" in err and "Traceback" not in err


# What `fmt` and `diff` need beyond the parser: `check` must not import them to build its parser.
HEAVY = ("marionette_lang.format", "marionette_lang.format.layout", "marionette_lang.format.model",
         "marionette_lang.diff.compare", "marionette_lang.diff.motion", "marionette_lang.diff.snapshot",
         "marionette_lang.diff.sources", "subprocess")


def test_check_does_not_import_the_formatter_or_the_diff_engine() -> None:
    code = ("import sys\nfrom marionette_lang.cli import main\n"
            f"status = main(['check', {str(WAVE)!r}])\n"
            f"print(status, [m for m in {HEAVY!r} if m in sys.modules])")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert run.stdout.strip() == "0 []", run.stdout + run.stderr


def test_every_command_is_a_module_of_one_shape() -> None:
    """cli.py lists each command's help line so that `--help` imports none; the module's must agree."""
    from marionette_lang.cli import COMMANDS, command_module

    for name, command in COMMANDS.items():
        module = command_module(name)
        assert (name, command.help) == (module.NAME, module.HELP), module.__name__
        assert callable(module.arguments) and callable(module.run), module.__name__


def _commands_imported(argv: list[str]) -> tuple[int, list[str]]:
    """main(argv)'s status in a fresh process, and the command-layer modules it imported."""
    code = ("import json, sys\nfrom marionette_lang.cli import main\n"
            f"status = main({argv!r})\n"
            "print(json.dumps([status, sorted(m for m in sys.modules if m.startswith('marionette_lang.commands.'))]))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    status, modules = json.loads(run.stdout.strip().splitlines()[-1])
    return status, modules


def test_only_the_command_asked_for_is_imported() -> None:
    assert _commands_imported(["--help"]) == (0, ["marionette_lang.commands.options"])
    assert _commands_imported(["check", str(WAVE)]) == (
        0, ["marionette_lang.commands.check", "marionette_lang.commands.options"])
