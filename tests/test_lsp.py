"""`marionette lsp`: the language server driven as an editor would, a subprocess over stdio.

A small JSON-RPC client with Content-Length framing speaks to `python -m marionette_lang lsp`;
one server serves the module's tests, each on its own documents.
"""

from __future__ import annotations

import json
import queue
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import pytest

from marionette_lang.compiler.source import STD_DIR

TIMEOUT = 120.0  # generous: a slow machine must not fail these, and nothing measures time


def uri(path: Path) -> str:
    return path.resolve().as_uri()


class Client:
    """Requests wait for their response; notifications from the server queue up for `wait`."""

    def __init__(self, cwd: Path, log: IO[bytes], *args: str):
        self.proc = subprocess.Popen([sys.executable, "-m", "marionette_lang", "lsp", *args], cwd=cwd,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log)
        self.inbox: queue.Queue[dict[str, Any] | None] = queue.Queue()
        self.notes: list[dict[str, Any]] = []
        self.next_id = 0
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        out = self.proc.stdout
        assert out is not None
        while True:
            headers: dict[str, str] = {}
            while (line := out.readline()) not in (b"\r\n", b""):
                key, _, value = line.decode("ascii").partition(":")
                headers[key.strip().lower()] = value.strip()
            if not line:
                self.inbox.put(None)
                return
            self.inbox.put(json.loads(out.read(int(headers["content-length"]))))

    def send(self, message: dict[str, Any]) -> None:
        body = json.dumps({"jsonrpc": "2.0", **message}).encode()
        stdin = self.proc.stdin
        assert stdin is not None
        stdin.write(b"Content-Length: %d\r\n\r\n" % len(body) + body)
        stdin.flush()

    def _take(self) -> dict[str, Any]:
        message = self.inbox.get(timeout=TIMEOUT)
        assert message is not None, "the server closed its output"
        if "method" in message and "id" in message:  # a request from the server: accept it
            self.send({"id": message["id"], "result": None})
        elif "method" in message:
            self.notes.append(message)
        return message

    def request(self, method: str, params: Any) -> Any:
        self.next_id += 1
        self.send({"id": self.next_id, "method": method, "params": params})
        while True:
            message = self._take()
            if message.get("id") == self.next_id and "method" not in message:
                assert "error" not in message, message["error"]
                return message["result"]

    def notify(self, method: str, params: Any) -> None:
        self.send({"method": method, "params": params})

    def wait(self, method: str, match: Callable[[dict[str, Any]], bool]) -> dict[str, Any]:
        """The first notification `method` whose params match, past or to come (each is taken once)."""
        while True:
            for note in self.notes:
                if note["method"] == method and match(note["params"]):
                    self.notes.remove(note)
                    return note["params"]
            self._take()

    def diagnostics(self, doc: str, version: int) -> list[dict[str, Any]]:
        params = self.wait("textDocument/publishDiagnostics",
                           lambda p: p["uri"] == doc and p.get("version") == version)
        return params["diagnostics"]

    def open(self, path: Path, text: str, version: int = 1) -> str:
        doc = uri(path)
        self.notify("textDocument/didOpen",
                    {"textDocument": {"uri": doc, "languageId": "marionette", "version": version, "text": text}})
        return doc

    def at(self, method: str, doc: str, line: int, character: int) -> Any:
        return self.request(method, {"textDocument": {"uri": doc}, "position": {"line": line, "character": character}})


@contextmanager
def started(root: Path, *args: str) -> Iterator[tuple[Client, dict[str, Any]]]:
    """`marionette lsp ARGS` in `root`, initialized; shut down and exited cleanly at the end."""
    with (root / "server.log").open("wb") as log:
        client = Client(root, log, *args)
        capabilities = client.request("initialize", {"processId": None, "rootUri": uri(root), "capabilities": {}})
        client.notify("initialized", {})
        yield client, capabilities
        client.request("shutdown", None)
        client.notify("exit", None)
        assert client.proc.wait(timeout=TIMEOUT) == 0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Client, dict[str, Any]]]:
    with started(tmp_path_factory.mktemp("lsp")) as running:
        yield running


def position(text: str, word: str, nth: int = 0) -> tuple[int, int]:
    """The 0-based line and character of the nth `word` in text."""
    start = -1
    for _ in range(nth + 1):
        start = text.index(word, start + 1)
    before = text[:start]
    return before.count("\n"), start - (before.rfind("\n") + 1)


SCENE = """marionette 1
use std.human

pose hi for human {
  left_arm x 10deg y -20deg
}

script wave for human {
  key rest then 10
  key hi
}

scene main {
  frames 0..10
  figure ann : female_50 {
    play wave from 0
  }
}
"""


def test_initialize_advertises_the_features(server: tuple[Client, dict[str, Any]]) -> None:
    _, result = server
    caps = result["capabilities"]
    assert result["serverInfo"]["name"] == "marionette"
    assert caps["hoverProvider"] and caps["definitionProvider"] and caps["documentFormattingProvider"]
    sync = caps["textDocumentSync"]
    assert sync["openClose"] and sync["change"] in (1, 2)


def test_diagnostics_as_you_type_then_cleared(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    client, _ = server
    path = tmp_path / "typing.mar"  # never saved: the buffer is what is compiled
    broken = SCENE.replace(": female_50", ": femal_50")
    doc = client.open(path, broken)
    [diag] = client.diagnostics(doc, 1)
    line, char = position(broken, "femal_50")
    assert diag["code"] == "E030" and diag["severity"] == 1 and diag["source"] == "marionette"
    assert diag["range"] == {"start": {"line": line, "character": char},
                             "end": {"line": line, "character": char + len("femal_50")}}
    assert "unknown class or species `femal_50`" in diag["message"] and "female_50" in diag["message"].split("hint")[1]
    client.notify("textDocument/didChange", {"textDocument": {"uri": doc, "version": 2},
                                             "contentChanges": [{"text": SCENE}]})
    assert client.diagnostics(doc, 2) == []
    other = client.open(tmp_path / "closing.mar", broken)
    assert client.diagnostics(other, 1)
    client.notify("textDocument/didClose", {"textDocument": {"uri": other}})  # closing clears its diagnostics
    closed = client.wait("textDocument/publishDiagnostics", lambda p: p["uri"] == other and "version" not in p)
    assert closed["diagnostics"] == []


def test_a_syntax_error_and_an_incremental_fix(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    client, _ = server
    broken = SCENE.replace("frames 0..10", "frames 0..10 ]")
    doc = client.open(tmp_path / "syntax.mar", broken)
    [diag] = client.diagnostics(doc, 1)
    line, char = position(broken, "]")
    assert diag["code"] == "E001" and "unexpected character `]`" in diag["message"]
    assert diag["range"] == {"start": {"line": line, "character": char}, "end": {"line": line, "character": char + 1}}
    edit = {"range": {"start": {"line": line, "character": char - 1}, "end": {"line": line, "character": char + 1}},
            "text": ""}
    client.notify("textDocument/didChange", {"textDocument": {"uri": doc, "version": 2}, "contentChanges": [edit]})
    assert client.diagnostics(doc, 2) == []


def test_hover_on_a_segment_shows_its_dimensions_and_limits(server: tuple[Client, dict[str, Any]],
                                                           tmp_path: Path) -> None:
    client, _ = server
    doc = client.open(tmp_path / "hover.mar", SCENE)
    client.diagnostics(doc, 1)
    line, char = position(SCENE, "left_arm")
    hover = client.at("textDocument/hover", doc, line, char + 3)
    text = hover["contents"]["value"]
    assert "`left_arm`" in text and "class `human`" in text
    assert "length 30.13cm" in text and "radius 4.5cm" in text
    assert "limit x -20deg..150deg · y -160deg..50deg · z 0deg..0deg" in text
    assert hover["range"]["start"] == {"line": line, "character": char}
    line, char = position(SCENE, "female_50")
    text = client.at("textDocument/hover", doc, line, char)["contents"]["value"]
    assert "**species** `female_50` of class `human`" in text and "std.human" in text


def test_definition_of_a_species_in_the_std_library(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    client, _ = server
    doc = client.open(tmp_path / "define.mar", SCENE)
    line, char = position(SCENE, "female_50")
    location = client.at("textDocument/definition", doc, line, char + 2)
    human = STD_DIR / "human.mar"
    assert location["uri"] == uri(human)
    species_line, _ = position(human.read_text(encoding="utf-8"), "species female_50")
    assert location["range"]["start"] == {"line": species_line, "character": 0}
    line, char = position(SCENE, "wave from")  # `play wave` lands on the script in the same buffer
    location = client.at("textDocument/definition", doc, line, char)
    assert location["uri"] == doc and location["range"]["start"]["line"] == position(SCENE, "script wave")[0]


def test_definition_of_a_pose_in_another_file(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    client, _ = server
    poses = "marionette 1\nuse std.human\n\n# shared poses\npose reach for human {\n  right_arm x -90deg\n}\n"
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "poses.mar").write_text(poses, encoding="utf-8")
    main = ('marionette 1\nuse "lib/poses.mar"\n\npose higher : reach { right_forearm y -30deg }\n\n'
            "script s for human {\n  key reach then 5\n  key higher\n}\n")
    doc = client.open(tmp_path / "main.mar", main)  # not on disk: `use` resolves beside its path all the same
    assert client.diagnostics(doc, 1) == []
    target = position(poses, "pose reach")
    for line, char in (position(main, "reach"), position(main, "reach", 1)):  # a pose base, a script key
        location = client.at("textDocument/definition", doc, line, char)
        assert location["uri"] == uri(tmp_path / "lib" / "poses.mar")
        assert location["range"]["start"] == {"line": target[0], "character": 0}


def test_definition_through_a_module_alias(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    client, _ = server
    lib = "marionette 1\nuse std.human\n\nspecies tall : human { stature 190cm }\n"
    (tmp_path / "people.mar").write_text(lib, encoding="utf-8")
    main = ('marionette 1\nuse "people.mar" as people\nuse std.human\n\n'
            "scene s {\n  frames 0..1\n  figure bo : people.tall { }\n}\n")
    doc = client.open(tmp_path / "aliased.mar", main)
    assert client.diagnostics(doc, 1) == []
    line, char = position(main, "people.tall")
    location = client.at("textDocument/definition", doc, line, char + len("people.t"))
    assert location["uri"] == uri(tmp_path / "people.mar")
    assert location["range"]["start"] == {"line": position(lib, "species tall")[0], "character": 0}
    location = client.at("textDocument/definition", doc, *position(main, "people\n"))  # the alias: its file
    assert location["uri"] == uri(tmp_path / "people.mar")


def test_an_unsaved_used_buffer_is_read_instead_of_its_file(server: tuple[Client, dict[str, Any]],
                                                            tmp_path: Path) -> None:
    client, _ = server
    (tmp_path / "lib.mar").write_text("marionette 1\nuse std.human\n", encoding="utf-8")
    typo = "marionette 1\nuse std.human\npose wide for human { left_arn y 20deg }\n"
    lib = client.open(tmp_path / "lib.mar", typo)
    assert [d["code"] for d in client.diagnostics(lib, 1)] == ["E030"]
    main = 'marionette 1\nuse "lib.mar"\npose wider : wide { right_arm y 20deg }\n'
    doc = client.open(tmp_path / "uses_lib.mar", main)
    diags = client.diagnostics(doc, 1)  # in lib.mar (for `wide` and `wider`): at the top, the real place related
    assert diags and all(d["code"] == "E030" and "lib.mar:3:" in d["message"] for d in diags)
    assert {d["range"]["start"]["line"] for d in diags} == {0}
    [related] = diags[0]["relatedInformation"]
    assert related["location"]["uri"] == lib and related["location"]["range"]["start"] == {
        "line": 2, "character": position(typo, "left_arn")[1]}
    client.notify("textDocument/didChange", {"textDocument": {"uri": lib, "version": 2}, "contentChanges": [
        {"text": typo.replace("left_arn", "left_arm")}]})
    assert client.diagnostics(lib, 2) == []
    assert client.diagnostics(doc, 1) == []  # its dependant is checked again with the fixed buffer
    location = client.at("textDocument/definition", doc, *position(main, "wide {"))
    assert location["uri"] == lib and location["range"]["start"]["line"] == 2
    client.open(tmp_path / "fresh.mar", "marionette 1\nuse std.human\npose new for human { }\n")  # never saved
    doc = client.open(tmp_path / "uses_fresh.mar", 'marionette 1\nuse "fresh.mar"\npose newer : new { }\n')
    assert client.diagnostics(doc, 1) == []


def test_hover_on_a_species_segment_shows_the_scaled_body(server: tuple[Client, dict[str, Any]],
                                                          tmp_path: Path) -> None:
    client, _ = server
    text = "marionette 1\nuse std.human\n\nspecies big : human {\n  scale 2\n  segment left_arm radius 9cm\n}\n"
    doc = client.open(tmp_path / "big.mar", text)
    assert client.diagnostics(doc, 1) == []
    value = client.at("textDocument/hover", doc, *position(text, "left_arm"))["contents"]["value"]
    assert "species `big` (class `human`)" in value and "length 60.26cm" in value and "radius 9cm" in value


def test_positions_count_utf16_code_units() -> None:
    from lsprotocol import types
    from pygls.workspace.position_codec import PositionCodec

    from marionette_lang.core.diagnostics import Span
    from marionette_lang.lsp.positions import from_position, lines_of, to_range

    lines = lines_of('take "\U0001f600.mtake" via suit\r\nnext')
    codec = PositionCodec()  # UTF-16: the emoji is two code units, one code point
    where = to_range(Span("f", 1, 20, 1, 24), lines, codec)  # `suit`: 1-based code point columns 20..24
    assert (where.start.line, where.start.character, where.end.character) == (0, 20, 24)
    assert from_position(types.Position(0, 21), lines, codec) == (1, 21)  # 0-based UTF-16 21 is code point 20
    assert from_position(types.Position(1, 2), lines, codec) == (2, 3)


def test_formatting_returns_the_formatter_output(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    import marionette_lang.format as fmt  # a hard requirement: the server formats with it

    client, _ = server
    path = tmp_path / "messy.mar"
    messy = SCENE.replace("  left_arm x 10deg", "      left_arm    x 10deg").replace("frames 0..10", "frames   0..10")
    doc = client.open(path, messy)
    edits = client.request("textDocument/formatting", {"textDocument": {"uri": doc},
                                                       "options": {"tabSize": 2, "insertSpaces": True}})
    [edit] = edits
    assert edit["newText"] == fmt.format_source(messy, str(path))
    lines = messy.split("\n")
    assert edit["range"] == {"start": {"line": 0, "character": 0},
                             "end": {"line": len(lines) - 1, "character": len(lines[-1])}}


PEOPLE = """marionette 1
use std.human

species tall : human { stature 190cm }

tracker suit for human {
  ids 0..9
  led 1 2 -> right_arm
}
"""
TRACKED = """marionette 1
use std.human
use "people.mar" as humans

class puppet : human {
  segment tail parent pelvis length 20cm
}

pose lean for human {
  left_arm x 10deg
}

tracker suit for human {
  led 1 2 -> left_arm
  led 3 4 -> left_forearm
}

scene s {
  frames 0..1
  figure a : female_50 {
    take "a.mtake" via suit
  }
  figure b : humans.tall {
    take "b.mtake" via humans.suit
  }
}
"""


def std_line(word: str) -> int:
    return position((STD_DIR / "human.mar").read_text(encoding="utf-8"), word)[0]


def test_definition_of_trackers_and_classes(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    """`via suit` and `via humans.suit` land on their trackers; `for human` and a class base on the class."""
    client, _ = server
    (tmp_path / "people.mar").write_text(PEOPLE, encoding="utf-8")
    doc = client.open(tmp_path / "tracked.mar", TRACKED)
    location = client.at("textDocument/definition", doc, *position(TRACKED, "suit\n"))
    assert location["uri"] == doc
    assert location["range"]["start"] == {"line": position(TRACKED, "tracker suit")[0], "character": 0}
    line, char = position(TRACKED, "humans.suit")
    location = client.at("textDocument/definition", doc, line, char + len("humans.s"))
    assert location["uri"] == uri(tmp_path / "people.mar")
    assert location["range"]["start"] == {"line": position(PEOPLE, "tracker suit")[0], "character": 0}
    human = uri(STD_DIR / "human.mar")
    for line, char in (position(TRACKED, "human {\n  left_arm"),  # `for human` of a pose
                       position(TRACKED, "human {\n  led"),  # `for human` of a tracker
                       position(TRACKED, "human {\n  segment tail")):  # `: human`, a class's base
        location = client.at("textDocument/definition", doc, line, char + 2)
        assert location is not None and location["uri"] == human, (line, char)
        assert location["range"]["start"] == {"line": std_line("class human"), "character": 0}


def test_hover_on_a_tracker(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    client, _ = server
    (tmp_path / "people.mar").write_text(PEOPLE, encoding="utf-8")
    doc = client.open(tmp_path / "tracked.mar", TRACKED)
    for word in ("suit for", "suit\n"):  # declared, and named by `via`
        hover = client.at("textDocument/hover", doc, *position(TRACKED, word))
        text = hover["contents"]["value"]
        assert "```marionette\ntracker suit for human {\n```" in text, text
        assert "**tracker** `suit` for `human` · 2 LED groups" in text, text
        assert f"tracked.mar, line {position(TRACKED, 'tracker suit')[0] + 1}" in text, text
    line, char = position(TRACKED, "humans.suit")
    text = client.at("textDocument/hover", doc, line, char + len("humans.s"))["contents"]["value"]
    assert "**tracker** `humans.suit` for `human` · 1 LED group · LED ids 0..9" in text, text
    assert "people.mar, line 6" in text, text


OUTSIDE = """marionette 1
use "../shared/poses.mar"

script s for human {
  key reach
}
"""


def test_use_outside_the_root_and_the_servers_flag(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    """E130's hint names what the server takes, `marionette lsp --allow-outside-root`, which lets `use` out."""
    client, _ = server
    (tmp_path / "show").mkdir()
    (tmp_path / "shared").mkdir()
    (tmp_path / "show" / "marionette.toml").write_text("", encoding="utf-8")
    poses = "marionette 1\nuse std.human\npose reach for human { right_arm x -90deg }\n"
    (tmp_path / "shared" / "poses.mar").write_text(poses, encoding="utf-8")
    path = tmp_path / "show" / "main.mar"
    [diag] = client.diagnostics(client.open(path, OUTSIDE), 1)
    assert diag["code"] == "E130" and "climbs out of the project root" in diag["message"], diag
    hint = diag["message"].split("\nhint: ")[1]
    assert "start the language server as `marionette lsp --allow-outside-root` (docs/editors.md)" in hint, hint
    assert "pass --allow-outside-root" not in hint
    with started(tmp_path, "--allow-outside-root") as (outside, _):
        doc = outside.open(path, OUTSIDE)
        assert outside.diagnostics(doc, 1) == []
        location = outside.at("textDocument/definition", doc, *position(OUTSIDE, "reach"))
        assert location["uri"] == uri(tmp_path / "shared" / "poses.mar")


def test_hover_and_definition_answer_from_the_last_version_that_parsed(server: tuple[Client, dict[str, Any]],
                                                                        tmp_path: Path) -> None:
    """Mid-edit the buffer has a syntax error: on the lines left as they were, hover and go-to-definition
    answer from the last version that parsed, at the places those lines are now; a changed line gets
    nothing."""
    client, _ = server
    doc = client.open(tmp_path / "midedit.mar", SCENE)
    assert client.diagnostics(doc, 1) == []
    typing = "marionette 1\nuse std.human\n\n# a new comment line moves everything down\n" + SCENE.split("\n", 2)[2]
    typing = typing.replace("key rest then 10", "key rest then 10 ]")  # mid-edit: not valid
    client.notify("textDocument/didChange", {"textDocument": {"uri": doc, "version": 2},
                                             "contentChanges": [{"text": typing}]})
    [diag] = client.diagnostics(doc, 2)
    assert diag["code"] == "E001"
    line, char = position(typing, "left_arm")
    hover = client.at("textDocument/hover", doc, line, char + 2)
    assert "`left_arm`" in hover["contents"]["value"] and "length 30.13cm" in hover["contents"]["value"]
    assert hover["range"]["start"] == {"line": line, "character": char}  # where it is now, one line down
    line, char = position(typing, "wave from")
    location = client.at("textDocument/definition", doc, line, char)
    assert location["uri"] == doc and location["range"]["start"]["line"] == position(typing, "script wave")[0]
    line, char = position(typing, "rest then 10 ]")  # the line being edited: no stale answer
    assert client.at("textDocument/hover", doc, line, char) is None


LAYERED = """class arm {
  segment upper parent root length 30cm
  segment lower parent upper length 25cm
}
pose bend for arm { lower y 40deg }
pose reach for arm { upper x 30deg; lower y 10deg }
script fix for arm { key bend }
script reach for arm { key reach }
scene s {
  frames 0..10
  figure a : arm {
    play fix from 0
    play reach from 0
  }
  figure b : arm { play reach from 0; play fix from 0 add weight 0.5 blend 4 }
}
"""


def test_layers_hover_and_the_hidden_source_warning(server: tuple[Client, dict[str, Any]], tmp_path: Path) -> None:
    """Issue 16: hover on a play shows its layer; W160 is at the hidden source, related to the hider."""
    client, _ = server
    doc = client.open(tmp_path / "layers.mar", LAYERED)
    [diag] = client.diagnostics(doc, 1)
    line, char = position(LAYERED, "play fix from 0")
    assert diag["code"] == "W160" and diag["severity"] == 2
    assert diag["range"]["start"] == {"line": line, "character": char}
    [related] = diag["relatedInformation"]
    line, char = position(LAYERED, "play reach from 0")
    assert related["location"]["range"]["start"] == {"line": line, "character": char}
    assert related["location"]["uri"] == doc and "script `reach` hides it here" in related["message"]
    line, char = position(LAYERED, "fix", 2)  # figure b's `play fix`
    text = client.at("textDocument/hover", doc, line, char)["contents"]["value"]
    assert "**script** `fix` for `arm`" in text
    assert "**layer** drives `lower`" in text and "`add`" in text and "weight 0.5" in text
    assert "blend 4 frames" in text
    line, char = position(LAYERED, "add weight")
    text = client.at("textDocument/hover", doc, line, char + 1)["contents"]["value"]
    assert text.startswith("**layer** drives `lower`")
    line, char = position(LAYERED, "reach", 3)  # figure a's `play reach`: replaces
    text = client.at("textDocument/hover", doc, line, char)["contents"]["value"]
    assert "**layer** drives `upper`, `lower` · replaces what is below" in text
