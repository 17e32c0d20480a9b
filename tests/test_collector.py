"""The front end runs with the cyclic garbage collector paused (compiler/collector.py), which is only
sound while it makes no reference cycles: its trees must be freed by reference counting alone."""

from __future__ import annotations

import gc
import threading
from pathlib import Path

import pytest

from marionette_lang.compiler import compile_path
from marionette_lang.compiler.collector import paused
from marionette_lang.core.diagnostics import Diagnostics

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "examples").glob("*.mar"))


@pytest.fixture
def collector_off():
    was = gc.isenabled()
    gc.collect()
    gc.disable()
    yield
    if was:
        gc.enable()


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_compiling_leaves_no_cyclic_garbage(path: Path, collector_off: None) -> None:
    assert compile_path(path, Diagnostics()) is not None  # first: imports and caches may make cycles once
    gc.collect()
    program = compile_path(path, Diagnostics())
    assert program is not None
    del program
    assert gc.collect() == 0, "the front end made a reference cycle: its objects now wait for the collector"


def test_a_file_with_errors_leaves_no_cyclic_garbage(tmp_path: Path, collector_off: None) -> None:
    bad = tmp_path / "bad.mar"
    bad.write_text('use "std/human.mar"\nscene s {\n  frames 0..9\n  figure a : nobody {}\n}\n', encoding="utf-8")
    compile_path(bad, Diagnostics())
    gc.collect()
    diags = Diagnostics()
    assert compile_path(bad, diags) is None and diags.has_errors
    del diags
    assert gc.collect() == 0


def test_paused_restores_the_collector_and_nests() -> None:
    was = gc.isenabled()
    gc.enable()
    try:
        with paused():
            assert not gc.isenabled()
            with paused():
                assert not gc.isenabled()
            assert not gc.isenabled()  # only the outermost block turns it back on
        assert gc.isenabled()
        gc.disable()
        with paused():
            pass
        assert not gc.isenabled()  # it was off before: it stays off
    finally:
        gc.enable() if was else gc.disable()


def test_paused_across_threads_resumes_once_all_are_done() -> None:
    gc.enable()
    inside, release = threading.Event(), threading.Event()

    def hold() -> None:
        with paused():
            inside.set()
            release.wait(5)

    worker = threading.Thread(target=hold)
    worker.start()
    assert inside.wait(5)
    with paused():
        pass
    assert not gc.isenabled()  # the other thread's block is still open
    release.set()
    worker.join(5)
    assert gc.isenabled()


def test_an_exception_inside_still_resumes() -> None:
    gc.enable()
    with pytest.raises(RuntimeError), paused():
        raise RuntimeError("boom")
    assert gc.isenabled()


def test_compile_path_resumes_the_collector_when_a_stage_raises(monkeypatch: pytest.MonkeyPatch) -> None:
    import marionette_lang.compiler.declarations as declarations

    def broken(*_: object) -> None:
        raise RuntimeError("a stage broke")

    gc.enable()
    monkeypatch.setattr(declarations, "collect", broken)
    with pytest.raises(RuntimeError, match="a stage broke"):
        compile_path(EXAMPLES[0], Diagnostics())
    assert gc.isenabled()
