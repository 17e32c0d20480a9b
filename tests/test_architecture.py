"""The acceptance test of issue 12: the package keeps its floors (docs/architecture.md).

The graph and the rules live in tests/architecture.py, shared with the doc's picture. The first
tests check marionette_lang itself; the rest run the same checker on tiny packages written to a
temporary folder, to show that each check does fail when its rule is broken."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from architecture import (
    DOC,
    END,
    FLOORS,
    PACKAGE,
    ROOT,
    START,
    Floors,
    Graph,
    mermaid,
    problems,
    with_picture,
)


@pytest.fixture(scope="module")
def found() -> dict[str, list[str]]:
    return problems(Graph.read(PACKAGE))


def _say(messages: list[str]) -> str:
    return "\n  " + "\n  ".join(messages)


def test_every_package_has_a_floor(found: dict[str, list[str]]) -> None:
    assert not found["unplaced"], _say(found["unplaced"])


def test_no_cycle_between_modules(found: dict[str, list[str]]) -> None:
    assert not found["cycles"], _say(found["cycles"])


def test_no_two_packages_import_each_other(found: dict[str, list[str]]) -> None:
    assert not found["two-way"], _say(found["two-way"])


def test_the_ground_floor_imports_nothing_above_it(found: dict[str, list[str]]) -> None:
    assert not found["ground"], _say(found["ground"])


def test_no_import_goes_up_a_floor(found: dict[str, list[str]]) -> None:
    assert not found["upward"], _say(found["upward"])


def test_only_the_command_layer_imports_argparse(found: dict[str, list[str]]) -> None:
    assert not found["argparse"], _say(found["argparse"])


def test_every_declared_sideways_pair_is_used() -> None:
    """An allowance nothing needs any more is an open door: drop it from FLOORS."""
    used = set(Graph.read(PACKAGE).crossings())
    assert not FLOORS.sideways - used, f"declared but unused: {sorted(FLOORS.sideways - used)}"


def test_the_picture_in_the_doc_is_current() -> None:
    doc = DOC.read_text(encoding="utf-8")
    assert doc == with_picture(doc, mermaid(Graph.read(PACKAGE))), "docs/architecture.md: run `make architecture`"


def test_the_readme_points_at_the_doc() -> None:
    assert "docs/architecture.md" in (ROOT / "README.md").read_text(encoding="utf-8")


# The checker itself, on synthetic packages.

TOY = Floors(floors={"__init__": 0, "base": 0, "mid": 1, "side": 1, "top": 2},
             sideways=frozenset({("side", "mid")}), argparse=frozenset({"top"}))


def toy(tmp_path: Path, files: dict[str, str]) -> Graph:
    """A package `toy` with the given modules (paths relative to it, sources), read as a graph."""
    root = tmp_path / "toy"
    for rel, text in {"__init__.py": "", "base/__init__.py": "", "mid/__init__.py": "", "side/__init__.py": "",
                      "top/__init__.py": "", **files}.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text, encoding="utf-8")
    return Graph.read(root)


def test_a_clean_toy_passes(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"base/ir.py": "", "mid/a.py": "from toy.base import ir\n",
                           "side/b.py": "from toy.mid import a\n", "top/c.py": "import argparse\nimport toy.side.b\n"})
    assert all(not v for v in problems(graph, TOY).values()), problems(graph, TOY)


def test_a_cycle_through_an_import_inside_a_function_is_reported(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "from toy.mid import b\n",
                           "mid/b.py": "def late():\n    from toy.mid.a import thing\n"})
    (cycle,) = problems(graph, TOY)["cycles"]
    assert "toy.mid.a" in cycle and "toy.mid.b" in cycle and "b.py:2" in cycle


def test_a_relative_import_is_resolved(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "from . import b\n", "mid/b.py": "from .a import thing\n",
                           "mid/pkg/__init__.py": "from .. import a\n"})
    assert graph.edges["toy.mid.a"] == {"toy.mid.b": 1}
    assert graph.edges["toy.mid.b"] == {"toy.mid.a": 1}
    assert graph.edges["toy.mid.pkg"] == {"toy.mid.a": 1}
    assert problems(graph, TOY)["cycles"]


def test_type_checking_imports_are_not_edges(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "from toy.mid import b\n",
                           "mid/b.py": "import typing\nif typing.TYPE_CHECKING:\n    from toy.mid.a import X\n"
                                       "else:\n    import toy.base\n"})
    assert graph.edges["toy.mid.b"] == {"toy.base": 5}
    assert not problems(graph, TOY)["cycles"]


def test_reaching_a_submodule_is_not_an_edge_to_its_package(tmp_path: Path) -> None:
    """`from toy.mid import a` and `import toy.mid.a` lead to toy.mid.a; `from toy.mid import name`
    where `name` is no module leads to toy.mid's __init__."""
    graph = toy(tmp_path, {"mid/a.py": "", "top/c.py": "from toy.mid import a\nimport toy.mid.a\n",
                           "top/d.py": "from toy.mid import VALUE\nfrom toy.mid.a import f\n"})
    assert graph.edges["toy.top.c"] == {"toy.mid.a": 1}
    assert graph.edges["toy.top.d"] == {"toy.mid": 1, "toy.mid.a": 2}


def test_two_packages_importing_each_other_are_reported(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "def f():\n    import toy.side.b\n", "side/b.py": "import toy.mid.c\n",
                           "mid/c.py": ""})
    found = problems(graph, TOY)
    assert not found["cycles"]
    (tie,) = found["two-way"]
    assert tie.startswith("mid <-> side") and "toy.mid.a (a.py:2) imports toy.side.b" in tie
    assert "toy.side.b (b.py:1) imports toy.mid.c" in tie


def test_the_ground_floor_importing_anything_else_is_reported(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"base/ir.py": "from toy.mid.a import Thing\n", "mid/a.py": ""})
    found = problems(graph, TOY)
    assert found["ground"] == ["the ground floor imports mid: toy.base.ir (ir.py:1) imports toy.mid.a"]
    assert not found["upward"]


def test_an_upward_import_is_reported(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "def f():\n    from toy.top import c\n", "top/c.py": ""})
    (up,) = problems(graph, TOY)["upward"]
    assert up == "mid (floor 1) imports top (floor 2), upward: toy.mid.a (a.py:2) imports toy.top.c"


def test_an_undeclared_import_on_one_floor_is_reported(tmp_path: Path) -> None:
    """side -> mid is declared; mid -> side is not."""
    graph = toy(tmp_path, {"mid/a.py": "import toy.side.b\n", "side/b.py": ""})
    (up,) = problems(graph, TOY)["upward"]
    assert up.startswith("mid imports side on its own floor 1") and "toy.mid.a (a.py:1)" in up


def test_a_package_without_a_floor_is_reported(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"extra/__init__.py": "import toy.base\n"})
    assert problems(graph, TOY)["unplaced"] == ["`extra` has no floor: add it to FLOORS in tests/architecture.py"]


def test_argparse_outside_the_command_layer_is_reported(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "from argparse import Namespace\n",
                           "side/b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import argparse\n",
                           "top/c.py": "import argparse\n"})
    found = problems(graph, TOY)["argparse"]
    assert [m.split(" ")[0] for m in found] == ["toy.mid.a", "toy.side.b"]
    assert "(b.py:3)" in found[1]


def test_the_picture_shows_floors_and_imports(tmp_path: Path) -> None:
    graph = toy(tmp_path, {"mid/a.py": "import toy.base\nimport toy.base.ir\n", "base/ir.py": "",
                           "top/c.py": "import toy.mid.a\n"})
    picture = mermaid(graph, TOY)
    assert picture.startswith("```mermaid\nflowchart TB\n") and picture.endswith("```\n")
    assert picture.index("floor 2") < picture.index("floor 1") < picture.index("floor 0")
    assert "pkg_mid -->|2| pkg_base" in picture and "pkg_top -->|1| pkg_mid" in picture
    doc = f"# t\n\n{START}\nold\n{END}\n\nafter\n"
    assert with_picture(doc, picture) == f"# t\n\n{START}\n{picture}{END}\n\nafter\n"
