"""The fuzz harness (issue 13, item 7): hostile inputs of every kind through the real `marionette` command.

Generators here turn a seed into inputs: mutated and crafted sources (.mar), `.npz` takes (zips of
`.npy` members whose headers are written with numpy.lib.format, then lied in), `.mtake` takes (the
record format of tracking/wire/mtake.py), rig.json calibrations, BVH and C3D files, and frames for
the language server. Each input runs in a worker process (`python tests/fuzz_harness.py run KIND`)
that caps its address space (RLIMIT_AS, 2 GB) and gives every input 10 s of CPU (interval timers that
raises a BaseException, which `cli.main`'s `except Exception` cannot swallow), calls
`marionette_lang.cli.main([...])` in-process, and prints one JSON line per input. An input passes
when it exits 0 or 1 (never 3, a traceback, a MemoryError or a hang), an exit 1 says where the
error is (`path:line:col: error[E...]` for text inputs, `path: error...` otherwise), and an error
leaves the case's folder exactly as it was (no output, no temporary file, inputs untouched).

Seeds make the inputs the same on every run, so CI sees one fixed corpus; `make fuzz` runs other
seeds for longer. Every input that ever failed is kept in tests/fixtures/fuzz/KIND/NAME/ (the files,
and case.json with the command line) and replayed by every run. docs/fuzzing.md says how to add one.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import hashlib
import io
import json
import os
import random
import re
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import zipfile
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures" / "fuzz"
KINDS = ("source", "npz", "mtake", "rig", "bvh", "c3d", "trc", "lsp")
MEMORY_LIMIT = 2 << 30  # bytes of address space per worker (and for the language server)
TIME_LIMIT = 10.0  # CPU seconds per input: more is a hang
WALL_LIMIT = 60.0  # wall-clock seconds per input, for a hang that waits rather than spins
LOCATED = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): error\[E\d{3}\]: \S", re.M)
NAMED = re.compile(r"^(?:\S.*?: )?error(?:\[E\d{3}\])?: \S", re.M)  # the file is named, if not located

# A special file in a case: a FIFO, a symlink (to /dev/zero, say) or a sparse file of a given size.
Special = dict[str, Any]


@dataclass
class Case:
    """One input: the files of its folder, the command line (`{dir}` is the folder) and what an error
    must look like. `writes` are the outputs a success may create; inputs must never change, except
    the sources `fmt` rewrites on success."""

    kind: str
    name: str  # short and unique: what the input is
    files: dict[str, bytes] = field(default_factory=dict)
    argv: list[str] = field(default_factory=list)
    located: bool = True  # an exit 1 names a line and column (text inputs) or just the file (binary ones)
    special: dict[str, Special] = field(default_factory=dict)
    rewrites: bool = False  # fmt: a success may rewrite the sources

    def digest(self) -> str:
        h = hashlib.sha1(json.dumps([self.argv, self.special, self.located], sort_keys=True).encode())
        for name in sorted(self.files):
            h.update(name.encode() + b"\0" + self.files[name])
        return h.hexdigest()[:10]


# --- mutation helpers ------------------------------------------------------------------------------

TOKEN = re.compile(r'"[^"\n]*"|#[^\n]*|[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?(?:[A-Za-z%]+(?:/[A-Za-z]+)?)?'
                   r"|[A-Za-z_][A-Za-z0-9_]*|\.\.|\r?\n|[ \t]+|.", re.S)
NUMBER = re.compile(r"(?P<num>[+-]?(?:\d+(?:\.\d+)?|\.\d+)(?:[eE][+-]?\d+)?)(?P<unit>(?:[A-Za-z%]+(?:/[A-Za-z]+)?)?)")
IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
EXTREME = ["0", "-0", "1e999", "-1e999", "1e308", "1e-320", "99999999999999", "1e12", "-1", "4e9", "1000000000",
           "0.000001", "nan", "inf", "18446744073709551616", "2147483648", "-2147483649"]
ODD = ["{", "}", ";", ":", ".", "..", ">", '"', "#", "\n", "\t", "\r\n", "\f", " ", "\x00", "\ufeff", "\u2028",
       "é", "\udcff", "a" * 300, '"/dev/zero"', '"/"', '""', '"."', '"x\x00y.mar"', "std.nope", "-", "->", "=", ","]
CHARS = "{}();:.#\"\\\n\t 0123456789-+.eExyzmcdgsrad/A_é\r\f\v\x00\x85\xa0\u2028\u2029"


def tokens(text: str) -> list[str]:
    return TOKEN.findall(text)


def mutate_text(rng: random.Random, text: str, vocab: list[str], edits: int | None = None) -> str:
    """`text` with one to four edits: characters, whole tokens, numbers pushed to extremes, lines."""
    for _ in range(edits or rng.choice([1, 1, 1, 2, 2, 3, 4])):
        op = rng.choice(["char", "token", "token", "name", "name", "number", "number", "number", "line"])
        if op == "char" or not text:
            i = rng.randrange(len(text) + 1)
            new = "".join(rng.choice(CHARS) for _ in range(rng.randint(0, 3)))
            text = text[:i] + new + text[i + rng.randint(0, 3):]
        elif op == "line":
            lines = text.split("\n")
            i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
            what = rng.choice(["delete", "duplicate", "swap", "repeat"])
            if what == "delete":
                del lines[i]
            elif what == "duplicate":
                lines.insert(j, lines[i])
            elif what == "swap":
                lines[i], lines[j] = lines[j], lines[i]
            else:  # one line many times: repeated declarations, long files
                lines[i:i] = [lines[i]] * rng.choice([10, 100, 1000])
            text = "\n".join(lines)
        else:
            toks = tokens(text)
            words = [k for k, t in enumerate(toks) if not t.isspace()] or [0]
            if op == "name":  # a name for another keeps the syntax, so the checks behind the parser run
                names = [k for k in words if k < len(toks) and IDENT.fullmatch(toks[k])]
                pool = [t for t in vocab if IDENT.fullmatch(t)]
                if names and pool:
                    toks[rng.choice(names)] = rng.choice(pool)
                    text = "".join(toks)
                    continue
            if op == "number":
                nums = [k for k in words if k < len(toks) and NUMBER.fullmatch(toks[k])]
                if nums:
                    k = rng.choice(nums)
                    toks[k] = rng.choice(EXTREME) + NUMBER.fullmatch(toks[k])["unit"]  # type: ignore[index]
                    text = "".join(toks)
                    continue
            k = rng.choice(words)
            what = rng.choice(["insert", "delete", "replace", "duplicate", "swap"])
            if what == "insert" or not toks:
                toks.insert(k, rng.choice(vocab))
            elif what == "delete":
                del toks[k:k + rng.randint(1, 3)]
            elif what == "replace":
                toks[k] = rng.choice(vocab)
            elif what == "duplicate":
                toks.insert(k, toks[k] + " ")
            else:
                j = rng.choice(words)
                toks[k], toks[j] = toks[j], toks[k]
            text = "".join(toks)
    return text


def encode(text: str) -> bytes:
    return text.encode("utf-8", "surrogateescape")


def flip_bytes(rng: random.Random, data: bytes, start: int = 0, stop: int | None = None, edits: int = 0) -> bytes:
    """A few bytes of data[start:stop] flipped, set to extremes, deleted or inserted."""
    out = bytearray(data)
    stop = len(out) if stop is None else min(stop, len(out))
    for _ in range(edits or rng.choice([1, 1, 2, 3, 8])):
        if stop <= start:
            break
        i = rng.randrange(start, stop)
        what = rng.choice(["flip", "flip", "extreme", "delete", "insert"])
        if what == "flip":
            out[i] ^= 1 << rng.randrange(8)
        elif what == "extreme":
            out[i] = rng.choice([0, 0xFF, 0x7F, 0x80])
        elif what == "delete":
            del out[i]
            stop -= 1
        else:
            out.insert(i, rng.randrange(256))
            stop += 1
    return bytes(out)


def _pick_weighted(rng: random.Random, table: list[tuple[int, Callable[[random.Random], Case]]]) -> Case:
    total = sum(w for w, _ in table)
    x = rng.randrange(total)
    for w, make in table:
        if x < w:
            return make(rng)
        x -= w
    raise AssertionError


# --- sources ---------------------------------------------------------------------------------------

def _examples() -> dict[str, str]:
    return {p.name: p.read_text(encoding="utf-8") for p in sorted((ROOT / "examples").glob("*.mar"))}


class Sources:
    """Mutated examples (check, compile, fmt), a mutated std.human used by path, and crafted hostile ones."""

    def __init__(self) -> None:
        self.examples = _examples()
        self.human = (ROOT / "marionette_lang" / "std" / "human.mar").read_text(encoding="utf-8")
        words = {t for text in [*self.examples.values(), self.human] for t in tokens(text)}
        self.vocab = sorted(words | set(ODD))

    def mutated(self, rng: random.Random) -> Case:
        name = rng.choice(sorted(self.examples))
        text = mutate_text(rng, self.examples[name], self.vocab)
        command = rng.choice(["check"] * 6 + ["check --clamp", "compile", "compile", "fmt"])
        files = {"case.mar": encode(text)}
        if command == "compile":
            argv = ["compile", "{dir}/case.mar", "-o", "{dir}/out." + rng.choice(["usda", "usdc"])]
        elif command == "fmt":
            argv = ["fmt", "{dir}/case.mar"]
        else:
            argv = [*command.split(), "{dir}/case.mar"]
        return Case("source", f"mutated {name} ({command})", files, argv, rewrites=command == "fmt")

    def human_by_path(self, rng: random.Random) -> Case:
        hosts = [n for n, t in self.examples.items() if "use std.human" in t]
        host = rng.choice(hosts)
        files = {"host.mar": encode(self.examples[host].replace("use std.human", 'use "human.mar"')),
                 "human.mar": encode(mutate_text(rng, self.human, self.vocab))}
        return Case("source", f"mutated std.human used by {host}", files, ["check", "{dir}/host.mar"])

    @staticmethod
    def crafted() -> Iterator[Case]:
        """Each crafted source once. One whose top-level file cannot be read, or that is refused on the
        command line, has no line to point at: its error names the file."""
        for name, text, argv, special in CRAFTED_SOURCES:
            files = {"case.mar": encode(text)} if text is not None else {}
            yield Case("source", f"crafted: {name}", files, list(argv), located=text is not None,
                       special=dict(special), rewrites=argv[0] == "fmt")

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        crafted = list(self.crafted())
        yield from crafted[:count]
        table = [(85, self.mutated), (15, self.human_by_path)]
        for _ in range(count - len(crafted)):
            yield _pick_weighted(rng, table)


_SCENE = "scene s {{\n  fps {fps}\n  {frames}\n  figure b : female_50 {{ {body} }}\n}}\n"


def _scene(body: str, fps: str = "30", frames: str = "frames 0..10", head: str = "use std.human\n") -> str:
    return head + _SCENE.format(fps=fps, frames=frames, body=body)


CHECK = ["check", "{dir}/case.mar"]
# Hostile sources of issue 13 and their kin, at sizes a fixed compiler answers in well under a second.
CRAFTED_SOURCES: list[tuple[str, str | None, tuple[str, ...], tuple[tuple[str, Special], ...]]] = [
    ("NUL byte in a use path", 'use "a\x00b.mar"\n' + _scene(""), tuple(CHECK), ()),
    ("300-character use path", f'use "{"a" * 300}.mar"\n' + _scene(""), tuple(CHECK), ()),
    ("use of a directory", 'use "sub"\n' + _scene(""), tuple(CHECK), (("sub", {"dir": True}),)),
    ("use of a FIFO", 'use "pipe.mar"\n' + _scene(""), tuple(CHECK), (("pipe.mar", {"fifo": True}),)),
    ("use of a symlink to /dev/zero", 'use "zero.mar"\n' + _scene(""), tuple(CHECK),
     (("zero.mar", {"symlink": "/dev/zero"}),)),
    ("key rest then 1000000000 without frames",
     "use std.human\nscript w for human {\n  fps 30\n  key rest then 1000000000\n  key rest\n}\n"
     "scene s {\n  fps 30\n  figure b : female_50 { play w from 0 }\n}\n", tuple(CHECK), ()),
    ("script at 0.001fps in a scene at 100000fps",
     "use std.human\nscript w for human {\n  fps 0.001\n  key rest then 10\n  key rest\n}\n"
     "scene s {\n  fps 100000\n  figure b : female_50 { play w from 0 }\n}\n", tuple(CHECK), ()),
    ("track at 1000000000",
     "use std.human\nscript w for human {\n  fps 30\n  key rest\n  track left_hand {\n    at 0 y 10deg\n"
     "    at 1000000000 y -10deg\n  }\n}\nscene s {\n  fps 30\n  figure b : female_50 { play w from 0 }\n}\n",
     tuple(CHECK), ()),
    ("100,000 keys", "use std.human\nscript w for human {\n  fps 30\n" + "  key rest then 1\n" * 100000
     + "  key rest\n}\nscene s {\n  fps 30\n  figure b : female_50 { play w from 0 }\n}\n", tuple(CHECK), ()),
    ("a pose of 4,000 repeated lines",
     "use std.human\npose p for human {\n" + "  left_knee x 10deg\n" * 4000 + "}\n" + _scene(""), tuple(CHECK), ()),
    ("a 1 MB line", "use std.human\n# " + "x" * (1 << 20) + "\n" + _scene(""), tuple(CHECK), ()),
    ("a 1 MB line to fmt", "use std.human\n" + _scene("") + "# " + "y" * (1 << 20) + "\n",
     ("fmt", "{dir}/case.mar"), ()),
    ("20 figures at points 5000000",
     "use std.human\nscene s {\n  fps 30\n  frames 0..1\n"
     + "".join(f"  figure f{i} : female_50 {{ style cloud {{ points 5000000 }} }}\n" for i in range(20)) + "}\n",
     ("compile", "{dir}/case.mar", "-o", "{dir}/out.usdc", "--bake"), ()),
    ("10,000 plain figures", "use std.human\nscene s {\n  fps 30\n  frames 0..1\n"
     + "".join(f"  figure f{i} : female_50 {{}}\n" for i in range(10000)) + "}\n", tuple(CHECK), ()),
    ("a 20,000-deep parent chain",
     "class worm {\n  segment s0 parent root length 1cm\n"
     + "".join(f"  segment s{i} parent s{i - 1} length 1cm\n" for i in range(1, 20000))
     + "}\nscene s { fps 30; frames 0..1; figure w : worm {} }\n",
     ("compile", "{dir}/case.mar", "-o", "{dir}/out.usdc"), ()),
    ("compile to the source itself", None, ("compile", "{dir}/case.usda"), ()),
    ("a source that is a FIFO", None, ("check", "{dir}/pipe.mar"), (("pipe.mar", {"fifo": True}),)),
    ("a source that is /dev/zero", None, ("check", "{dir}/zero.mar"), (("zero.mar", {"symlink": "/dev/zero"}),)),
    ("a source that is a directory", None, ("check", "{dir}/d.mar"), (("d.mar", {"dir": True}),)),
    ("deeply nested braces", "use std.human\n" + "{" * 50000 + "\n", tuple(CHECK), ()),
    ("a sparse 4 GB source", None, ("check", "{dir}/big.mar"), (("big.mar", {"sparse": 4 << 30}),)),
]
# "compile to the source itself" names the source case.usda: fix its files when it is made.
def _crafted_fixup(case: Case) -> Case:
    if case.name == "crafted: compile to the source itself":
        case.files = {"case.usda": encode(_scene(""))}
    return case


# --- .npz takes --------------------------------------------------------------------------------------

TAKE_SCENE = ("class bug {{\n  segment leg parent root length 10cm\n  segment foot parent leg length 5cm\n}}\n"
              'scene s {{\n  fps 30\n  {frames}\n  figure b : bug {{ take "t.npz"{rest} }}\n}}\n')


def _npy(array: Any, header: dict[str, Any] | None = None, version: tuple[int, int] = (1, 0),
         data: bytes | None = None) -> bytes:
    """An .npy member: numpy's own header for `array` (with `header`'s entries put over it) and its bytes."""
    import numpy as np

    buf = io.BytesIO()
    if header is None and data is None and version == (1, 0):
        np.lib.format.write_array(buf, np.asarray(array), allow_pickle=True)
        return buf.getvalue()
    arr = np.asarray(array)
    head = np.lib.format.header_data_from_array_1_0(arr)
    head.update(header or {})
    {(1, 0): np.lib.format.write_array_header_1_0, (2, 0): np.lib.format.write_array_header_2_0}.get(
        version, np.lib.format.write_array_header_2_0)(buf, head)
    out = buf.getvalue()
    if version not in ((1, 0), (2, 0)):
        out = out[:6] + bytes(version) + out[8:]
    return out + (arr.tobytes() if data is None else data)


def _raw_npy(header_text: str) -> bytes:
    """An .npy member whose header dict is this text, padded as numpy pads (for literals numpy never writes)."""
    text = header_text.encode("latin1")
    pad = 64 - (10 + len(text) + 1) % 64
    text += b" " * pad + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text


class Npz:
    """Takes for a three-segment class: members replaced, retyped, reshaped, lied about, zips damaged."""

    def base(self, frames: int = 5, kind: str = "angles") -> dict[str, Any]:
        import numpy as np

        rng = np.random.default_rng(frames)
        members: dict[str, Any] = {
            "format": np.array("marionette-take"), "version": np.array(1), "kind": np.array(kind),
            "fps": np.array(30.0), "class": np.array("bug" if kind == "angles" else ""),
            "source": np.array("fuzz"), "meta_keys": np.array([], dtype="<U1"),
            "meta_values": np.array([], dtype="<U1"),
        }
        if kind == "angles":
            members["names"] = np.array(["root", "leg", "foot"])
            members["angles"] = rng.uniform(-0.2, 0.2, (frames, 3, 3))
            members["root_at"] = rng.uniform(-0.1, 0.1, (frames, 3))
        else:
            members["names"] = np.array(["root", "leg", "foot"])
            members["points"] = rng.uniform(-1, 1, (frames, 3, 3))
        return members

    def member_values(self, rng: random.Random, name: str, value: Any) -> tuple[str, bytes]:
        """A hostile replacement for one member, as .npy bytes, and what it is."""
        import numpy as np

        arr = np.asarray(value)
        choices: list[tuple[str, Callable[[], bytes]]] = [
            ("object dtype", lambda: _npy(np.array([1, "a", None], dtype=object))),
            ("a string", lambda: _npy(np.array("thirty"))),
            ("an int", lambda: _npy(np.array(7))),
            ("a bool", lambda: _npy(np.array(True))),
            ("complex", lambda: _npy(arr.astype(complex) if arr.dtype.kind in "fi" else np.array(1j))),
            ("a vector", lambda: _npy(np.array([1, 2, 3]))),
            ("empty", lambda: _npy(np.zeros((0,)))),
            ("a 0-d float", lambda: _npy(np.array(rng.choice([0.0, -1.0, 1e308, float("nan"), float("inf"), 1e-320])))),
            ("big-endian", lambda: _npy(arr.astype(arr.dtype.newbyteorder(">")) if arr.dtype.kind != "O" else arr)),
            ("fortran order", lambda: _npy(np.asfortranarray(arr))),
            ("float32", lambda: _npy(arr.astype(np.float32) if arr.dtype.kind in "fi" else arr)),
            ("structured dtype", lambda: _npy(np.zeros(3, dtype=[("a", "<f8"), ("b", "<i4")]))),
            ("datetime", lambda: _npy(np.array(["2020-01-01"], dtype="datetime64[D]"))),
            ("void", lambda: _npy(np.zeros(2, dtype="V8"))),
            ("bytes", lambda: _npy(np.array([b"ab", b"cd"]))),
            ("declared (500000000,) <U1, no data", lambda: _npy(np.zeros(1, "<U1"), {"shape": (500000000,)}, data=b"")),
            ("declared (10**12,) <f8", lambda: _npy(np.zeros(1), {"shape": (10**12,)}, data=b"")),
            ("declared (2**62, 2**62)", lambda: _npy(np.zeros((1, 1)), {"shape": (2**62, 2**62)}, data=b"")),
            ("declared negative shape", lambda: _raw_npy("{'descr': '<f8', 'fortran_order': False, 'shape': (-1,), }")),
            ("declared 64 dimensions", lambda: _npy(np.zeros((1,) * 32), {"shape": (1,) * 64})),
            ("declared <U1000000000",
             lambda: _raw_npy("{'descr': '<U1000000000', 'fortran_order': False, 'shape': (1,), }")),
            ("short data", lambda: _npy(arr, data=arr.tobytes()[: max(0, arr.nbytes // 2)])),
            ("long data", lambda: _npy(arr, data=arr.tobytes() + b"\0" * 64)),
            ("header version 3.0", lambda: _npy(arr, version=(3, 0))),
            ("header version 9.9", lambda: _npy(arr, version=(9, 9))),
            ("header version 2.0", lambda: _npy(arr, version=(2, 0))),
            ("header not a dict", lambda: _raw_npy("[1, 2, 3]")),
            ("header a call", lambda: _raw_npy("__import__('os').getcwd()")),
            ("header missing descr", lambda: _raw_npy("{'fortran_order': False, 'shape': (3,), }")),
            ("header bad descr", lambda: _raw_npy("{'descr': 'nonsense', 'fortran_order': False, 'shape': (3,), }")),
            ("header length past the member", lambda: b"\x93NUMPY\x01\x00\xff\xff{'descr'"),
            ("no magic", lambda: b"not an npy file at all"),
            ("zero bytes", lambda: b""),
            ("NaN values", lambda: _npy(np.full(arr.shape, np.nan) if arr.dtype.kind == "f" else arr)),
            ("infinite values", lambda: _npy(np.full(arr.shape, np.inf) if arr.dtype.kind == "f" else arr)),
            ("huge values", lambda: _npy(np.full(arr.shape, 1e300) if arr.dtype.kind == "f" else arr)),
            ("one more frame", lambda: _npy(np.concatenate([arr, arr[:1]]) if arr.ndim >= 1 and len(arr) else arr)),
            ("one fewer name", lambda: _npy(arr[:-1] if arr.ndim >= 1 and len(arr) else arr)),
            ("transposed", lambda: _npy(arr.T.copy())),
            ("extra axis", lambda: _npy(arr[..., None])),
            ("a long string", lambda: _npy(np.array("x" * 100000))),
            ("non-ASCII names", lambda: _npy(np.array(["root", "légé", "\x00"]))),
            ("duplicate names", lambda: _npy(np.array(["root", "leg", "leg"]))),
            ("byte-flipped", lambda: flip_bytes(rng, _npy(arr), 0, 128)),
        ]
        what, make = rng.choice(choices)
        return what, make()

    def zipped(self, members: dict[str, bytes], rng: random.Random, compress: bool) -> bytes:
        """The members zipped with a fixed timestamp: `writestr` of a bare name stamps the clock's
        time, so two runs a second apart made different bytes (and a different corpus)."""
        buf = io.BytesIO()
        method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
        with zipfile.ZipFile(buf, "w", method) as z:
            for name, data in members.items():
                z.writestr(zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0)), data, compress_type=method)
        return buf.getvalue()

    def case(self, rng: random.Random) -> Case:
        kind = rng.choice(["angles", "angles", "angles", "points"])
        base = self.base(rng.choice([1, 2, 5, 40]), kind)
        members = {f"{k}.npy": _npy(v) for k, v in base.items()}
        what = ""
        compress = rng.random() < 0.7
        roll = rng.random()
        if roll < 0.55:  # one or two members replaced
            for _ in range(rng.choice([1, 1, 2])):
                key = rng.choice(sorted(base))
                how, members[f"{key}.npy"] = self.member_values(rng, key, base[key])
                what += f"{key}: {how}; "
        elif roll < 0.65:  # members missing, renamed or added
            key = rng.choice(sorted(base))
            how = rng.choice(["missing", "without .npy", "in a folder", "duplicated", "an extra member",
                              "a directory entry"])
            data = members.pop(f"{key}.npy")
            if how == "without .npy":
                members[key] = data
            elif how == "in a folder":
                members[f"sub/{key}.npy"] = data
            elif how == "duplicated":
                members[f"{key}.npy"] = data
                members[f"{key}.npy "] = data
            elif how == "an extra member":
                members[f"{key}.npy"] = data
                members["../evil.npy"] = data
            elif how == "a directory entry":
                members[f"{key}.npy"] = data
                members["dir/"] = b""
            what = f"{key}: {how}"
        else:
            what = "the zip damaged"
        data = self.zipped(members, rng, compress)
        if what == "the zip damaged":
            how = rng.choice(["flipped bytes", "truncated", "empty", "not a zip", "a zip of nothing", "doubled"])
            if how == "flipped bytes":
                data = flip_bytes(rng, data, edits=rng.choice([1, 2, 4, 16]))
            elif how == "truncated":
                data = data[: rng.randrange(len(data))]
            elif how == "empty":
                data = b""
            elif how == "not a zip":
                data = bytes(rng.randrange(256) for _ in range(rng.choice([1, 22, 100, 1000])))
            elif how == "a zip of nothing":
                data = self.zipped({}, rng, compress)
            else:
                data = data + data
            what += f": {how}"
        frames = rng.choice(["", "", "frames 0..3", "frames 0..100"])
        rest = rng.choice(["", "", " from 2", " offset 3"])
        files = {"case.mar": TAKE_SCENE.format(frames=frames, rest=rest).encode(), "t.npz": data}
        argv = rng.choice([["check", "{dir}/case.mar"]] * 3 + [["compile", "{dir}/case.mar", "-o", "{dir}/out.usda"]])
        return Case("npz", f"{kind} take, {what.strip('; ')} ({argv[0]})", files, argv)

    def special(self, rng: random.Random) -> Case:
        how, spec = rng.choice([("a FIFO", {"fifo": True}), ("a symlink to /dev/zero", {"symlink": "/dev/zero"}),
                                ("a directory", {"dir": True}), ("a sparse 20 GB file", {"sparse": 20 << 30}),
                                ("a dangling symlink", {"symlink": "/nonexistent/t.npz"})])
        files = {"case.mar": TAKE_SCENE.format(frames="frames 0..3", rest="").encode()}
        return Case("npz", f"take path is {how}", files, ["check", "{dir}/case.mar"], special={"t.npz": spec})

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        for _ in range(count):
            yield _pick_weighted(rng, [(97, self.case), (3, self.special)])


# --- .mtake takes and rig.json -------------------------------------------------------------------------

MAGIC = b"MTAKE\r\n\x1a"
LEDS = 8
TRACKER_SCENE = ('use std.human\ntracker suit for human {{\n  calibration "rig.json"\n  rate 120Hz\n'
                 "  led 0 1 2 -> left_forearm\n  led 3 4 5 -> right_forearm\n}}\n"
                 'scene s {{\n  fps 30\n  {frames}\n  figure b : female_50 {{ take "t.mtake" via suit{rest} }}\n}}\n')
SOLVE = ["solve", "{dir}/t.mtake", "--tracker", "suit", "{dir}/case.mar", "-o", "{dir}/out.npz"]


def _record(kind: int, payload: bytes) -> bytes:
    lead = struct.pack("<IB", len(payload) + 1, kind)
    return lead + payload + struct.pack("<I", zlib.crc32(payload, zlib.crc32(lead)))


def _mtake_head(header: bytes, version: int = 1) -> bytes:
    return struct.pack("<8sHI", MAGIC, version, len(header)) + header + struct.pack("<I", zlib.crc32(header))


def _frames(rng: random.Random, count: int, start: int = 0) -> bytes:
    import numpy as np

    from marionette_lang.tracking.wire.protocol import Frame, encode_frame

    gen = np.random.default_rng(rng.randrange(1 << 30))
    out = []
    for i in range(count):
        codes = gen.integers(200, 3900, (2, LEDS, 2))
        codes[gen.random((2, LEDS)) < 0.1] = -1
        out.append(encode_frame(Frame.from_codes((start + i) % (1 << 32), 8333 * i, codes)))
    return b"".join(out)


def rig_text(luts: bool = True) -> str:
    """rig.json for the default rig, with small lookup tables (as a calibrated rig has)."""
    import numpy as np

    from marionette_lang.tracking.optics.camera import Lut, Rig, default_rig, to_json

    rig = default_rig()
    if luts:
        rig = Rig(rig.cameras, tuple(Lut(np.zeros((3, 3)), np.zeros((3, 3))) for _ in rig.cameras), (0.5, 0.6))
    return to_json(rig)


def _events() -> list[dict[str, Any]]:
    return [{"kind": "lost", "offset": 10, "frame_number": 3, "count": 1, "message": "1 frame lost", "hint": ""}]


class Mtake:
    """Recordings: headers, records with good CRCs around bad payloads, lengths that lie, damage."""

    def __init__(self) -> None:
        self.rig = rig_text().encode()

    def good(self, rng: random.Random, parts: list[bytes] | None = None) -> bytes:
        head = _mtake_head(json.dumps({"format": "marionette-mtake", "created": "2026-01-01T00:00:00Z",
                                       "port": "fuzz"}, sort_keys=True).encode())
        if parts is None:
            parts = [_record(1, _frames(rng, rng.choice([3, 10, 30]))), _record(2, json.dumps(_events()[0]).encode()),
                     _record(1, _frames(rng, 5, 40)), _record(3, b'{"what":"stats","time":1.0}')]
        return head + b"".join(parts)

    def hostile(self, rng: random.Random) -> tuple[str, bytes]:
        good_frames = _record(1, _frames(rng, 4))
        ev = _events()[0]
        table: list[tuple[str, Callable[[], bytes]]] = [
            ("bad magic", lambda: b"MTAKX\r\n\x1a" + self.good(rng)[8:]),
            ("version 2", lambda: _mtake_head(b"{}", 2) + good_frames),
            ("version 0xFFFF", lambda: _mtake_head(b"{}", 0xFFFF)),
            ("header length 4 GB", lambda: struct.pack("<8sHI", MAGIC, 1, 0xFFFFFFFF) + b"{}"),
            ("header JSON broken (good CRC)", lambda: _mtake_head(b"{not json") + good_frames),
            ("header JSON a list", lambda: _mtake_head(b"[1, 2]") + good_frames),
            ("header JSON a number", lambda: _mtake_head(b"12") + good_frames),
            ("header JSON not UTF-8", lambda: _mtake_head(b'{"a": "\xff\xfe"}') + good_frames),
            ("header JSON 100000 deep", lambda: _mtake_head(b"[" * 100000 + b"]" * 100000) + good_frames),
            ("header CRC wrong", lambda: flip_bytes(rng, self.good(rng), 14, 20, 1)),
            ("event JSON broken (good CRC)", lambda: self.good(rng, [good_frames, _record(2, b"{oops")])),
            ("event missing a key", lambda: self.good(rng, [_record(2, json.dumps(
                {k: v for k, v in ev.items() if k != rng.choice(sorted(ev))}).encode())])),
            ("event of an unknown kind",
             lambda: self.good(rng, [_record(2, json.dumps({**ev, "kind": "nope"}).encode())])),
            ("event fields of the wrong type", lambda: self.good(rng, [_record(2, json.dumps(
                {**ev, rng.choice(sorted(ev)): rng.choice([None, [], {}, "x", 1e308, -1, 2**70])}).encode())])),
            ("event a list", lambda: self.good(rng, [_record(2, b"[1,2,3]")])),
            ("event 100000 deep", lambda: self.good(rng, [_record(2, b"[" * 100000 + b"]" * 100000)])),
            ("note not JSON", lambda: self.good(rng, [good_frames, _record(3, b"\xff\xfe")])),
            ("note a number", lambda: self.good(rng, [good_frames, _record(3, b"5")])),
            ("unknown record type", lambda: self.good(rng, [good_frames, _record(rng.choice([0, 4, 255]), b"x")])),
            ("frames record of garbage (good CRC)", lambda: self.good(rng, [_record(1, bytes(
                rng.randrange(256) for _ in range(rng.choice([1, 7, 100, 4000]))))])),
            ("frames record with one frame damaged", lambda: self.good(rng, [_record(1, flip_bytes(
                rng, _frames(rng, 6)))])),
            ("record length 0", lambda: self.good(rng, [good_frames, struct.pack("<IB", 0, 1) + b"\0" * 8])),
            ("record length 2**32-1",
             lambda: self.good(rng, [good_frames, struct.pack("<IB", 0xFFFFFFFF, 1) + b"\0" * 8])),
            ("record length 16 MB, file short", lambda: self.good(rng, [good_frames, struct.pack("<IB", 1 << 24, 1)])),
            ("truncated", lambda: (lambda d: d[: rng.randrange(len(d))])(self.good(rng))),
            ("flipped bytes", lambda: flip_bytes(rng, self.good(rng), edits=rng.choice([1, 2, 8]))),
            ("only a header", lambda: self.good(rng, [])),
            ("empty file", lambda: b""),
            ("frame numbers rewound and repeated", lambda: self.good(rng, [
                _record(1, _frames(rng, 5, 100)), _record(1, _frames(rng, 5, 50)), _record(1, _frames(rng, 5, 50))])),
            ("frame numbers wrapping at 2**32", lambda: self.good(rng, [_record(1, _frames(rng, 6, (1 << 32) - 3))])),
            ("frame numbers jumping by 2**31", lambda: self.good(rng, [
                _record(1, _frames(rng, 3)), _record(1, _frames(rng, 3, 1 << 31))])),
            ("a good take", lambda: self.good(rng)),
        ]
        what, make = rng.choice(table)
        return what, make()

    def case(self, rng: random.Random) -> Case:
        what, data = self.hostile(rng)
        files = {"t.mtake": data, "rig.json": self.rig}
        if rng.random() < 0.7:
            frames = rng.choice(["", "frames 0..10"])
            files["case.mar"] = TRACKER_SCENE.format(frames=frames, rest=rng.choice(["", " offset 3"])).encode()
            return Case("mtake", f"{what} (check)", files, ["check", "{dir}/case.mar"])
        files["case.mar"] = TRACKER_SCENE.format(frames="frames 0..1", rest="").encode()
        return Case("mtake", f"{what} (solve)", files, list(SOLVE), located=False)

    def special(self, rng: random.Random) -> Case:
        how, spec = rng.choice([("a FIFO", {"fifo": True}), ("a symlink to /dev/zero", {"symlink": "/dev/zero"}),
                                ("a directory", {"dir": True}), ("a sparse 20 GB file", {"sparse": 20 << 30,
                                                                                         "prefix": self.good(rng)})])
        files = {"rig.json": self.rig, "case.mar": TRACKER_SCENE.format(frames="frames 0..3", rest="").encode()}
        argv, located = rng.choice([(["check", "{dir}/case.mar"], True), (list(SOLVE), False)])
        return Case("mtake", f"take path is {how} ({argv[0]})", files, argv, located=located, special={"t.mtake": spec})

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        for _ in range(count):
            yield _pick_weighted(rng, [(95, self.case), (5, self.special)])


class Rigs:
    """rig.json: entries removed, retyped, pushed to extremes; JSON damaged; the file not a file."""

    def __init__(self) -> None:
        self.doc = json.loads(rig_text())
        self.take = Mtake().good(random.Random(1))

    def _paths(self, value: Any, at: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
        yield at
        if isinstance(value, dict):
            for k, v in value.items():
                yield from self._paths(v, (*at, k))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                yield from self._paths(v, (*at, i))

    def mutated(self, rng: random.Random) -> tuple[str, bytes]:
        doc = json.loads(json.dumps(self.doc))
        if rng.random() < 0.15:  # text-level damage
            text = rig_text().encode()
            how = rng.choice(["flipped bytes", "truncated", "empty", "a BOM", "not UTF-8", "NaN literal",
                              "1e999 literal", "100000 deep", "a 2**70 integer"])
            if how == "flipped bytes":
                return how, flip_bytes(rng, text, edits=rng.choice([1, 2, 8]))
            if how == "truncated":
                return how, text[: rng.randrange(len(text))]
            if how == "empty":
                return how, b""
            if how == "a BOM":
                return how, b"\xef\xbb\xbf" + text
            if how == "not UTF-8":
                return how, text.replace(b'"left"', b'"l\xffft"')
            if how == "NaN literal":
                return how, text.replace(b"3600.0", b"NaN", 1)
            if how == "1e999 literal":
                return how, text.replace(b"3600.0", b"1e999", 1)
            if how == "a 2**70 integer":
                return how, text.replace(b"3600.0", str(2**70).encode(), 1)
            return how, b'{"format": "marionette-rig", "cameras": ' + b"[" * 100000 + b"]" * 100000 + b"}"
        paths = list(self._paths(doc))[1:]
        edits = []
        for _ in range(rng.choice([1, 1, 2])):
            at = rng.choice(paths)
            parent = doc
            try:
                for k in at[:-1]:
                    parent = parent[k]
                old = parent[at[-1]]
            except (KeyError, IndexError, TypeError):
                continue
            if not isinstance(parent, (list, dict)):  # an earlier edit replaced a container: its paths are gone
                continue
            how = rng.choice(["remove", "null", "string", "bool", "empty list", "empty dict", "huge list", "nested",
                              "extreme", "extreme", "extreme", "duplicate"])
            new: Any
            if how == "remove":
                del parent[at[-1]]
                edits.append(f"{'/'.join(map(str, at))} removed")
                paths = list(self._paths(doc))[1:]
                continue
            if how == "extreme":
                new = rng.choice([0, -0.0, -1, 1e308, -1e308, 1e-320, 2**63, 4095, 4096, 100000, 1])
            elif how == "huge list":
                new = [1.0] * rng.choice([4, 1000, 200000])
            elif how == "nested":
                new = [[old]]
            elif how == "duplicate":
                new = old
                if isinstance(parent, list):
                    parent.append(old)
                    edits.append(f"{'/'.join(map(str, at[:-1]))} gained a copy")
                    continue
            else:
                new = {"null": None, "string": "12", "bool": True, "empty list": [], "empty dict": {}}[how]
            parent[at[-1]] = new
            edits.append(f"{'/'.join(map(str, at))} -> {how}")
        return "; ".join(edits) or "unchanged", json.dumps(doc).encode()

    def case(self, rng: random.Random) -> Case:
        what, data = self.mutated(rng)
        files = {"t.mtake": self.take, "rig.json": data}
        if rng.random() < 0.7:
            files["case.mar"] = TRACKER_SCENE.format(frames="frames 0..10", rest="").encode()
            return Case("rig", f"{what} (check)", files, ["check", "{dir}/case.mar"])
        files["case.mar"] = TRACKER_SCENE.format(frames="frames 0..1", rest="").encode()
        return Case("rig", f"{what} (solve)", files, list(SOLVE), located=False)

    def special(self, rng: random.Random) -> Case:
        how, spec = rng.choice([("a FIFO", {"fifo": True}), ("a symlink to /dev/zero", {"symlink": "/dev/zero"}),
                                ("a directory", {"dir": True}), ("a sparse 4 GB file", {"sparse": 4 << 30})])
        files = {"t.mtake": self.take, "case.mar": TRACKER_SCENE.format(frames="frames 0..3", rest="").encode()}
        return Case("rig", f"rig.json is {how}", files, ["check", "{dir}/case.mar"], special={"rig.json": spec})

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        for _ in range(count):
            yield _pick_weighted(rng, [(95, self.case), (5, self.special)])


# --- BVH and C3D -------------------------------------------------------------------------------------

class Bvh:
    """The BVH fixtures, and the CMU file's hierarchy with a few frames, mutated as text; deep hierarchies."""

    def __init__(self) -> None:
        self.bases = {p.name: p.read_text(encoding="utf-8", errors="surrogateescape")
                      for p in sorted((ROOT / "tests" / "fixtures" / "bvh").glob("*.bvh"))}
        cmu = (ROOT / "tests" / "data" / "cmu" / "131_01.bvh").read_text(encoding="utf-8")
        head, motion = cmu.split("MOTION", 1)
        rows = motion.strip().split("\n")[2:8]
        self.bases["131_01 (6 frames)"] = f"{head}MOTION\nFrames: {len(rows)}\nFrame Time: 0.008333\n" + "\n".join(rows)
        self.vocab = sorted({t for text in self.bases.values() for t in tokens(text)} | set(ODD) |
                            {"ROOT", "JOINT", "End", "Site", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame",
                             "Time:", "HIERARCHY", "Xrotation", "Yposition", "{", "}", "1e999", "nan", "-inf"})

    def deep(self, rng: random.Random) -> tuple[str, str]:
        depth = rng.choice([100, 1000, 5000])
        lines = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition "
                 "Zrotation Xrotation Yrotation"]
        for i in range(depth):
            lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
        lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * (depth + 1)
        lines += ["MOTION", "Frames: 1", "Frame Time: 0.04", " ".join(["0"] * (6 + 3 * depth))]
        return f"{depth}-deep hierarchy", "\n".join(lines) + "\n"

    def case(self, rng: random.Random) -> Case:
        if rng.random() < 0.03:
            what, text = self.deep(rng)
        else:
            name = rng.choice(sorted(self.bases))
            text = mutate_text(rng, self.bases[name], self.vocab)
            what = f"mutated {name}"
        files = {"in.bvh": encode(text)}
        return Case("bvh", what, files, ["import", "bvh", "{dir}/in.bvh", "-o", "{dir}/out.mar"])

    def special(self, rng: random.Random) -> Case:
        how, spec = rng.choice([("a FIFO", {"fifo": True}), ("a symlink to /dev/zero", {"symlink": "/dev/zero"}),
                                ("a directory", {"dir": True})])
        return Case("bvh", f"the BVH is {how}", {}, ["import", "bvh", "{dir}/in.bvh", "-o", "{dir}/out.mar"],
                    located=False, special={"in.bvh": spec})

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        for _ in range(count):
            yield _pick_weighted(rng, [(98, self.case), (2, self.special)])


class C3d:
    """C3D files written with the c3d package (and the Vicon file's first blocks), their header and
    parameter blocks damaged."""

    def __init__(self) -> None:
        self.bases = {"written (float)": self.written(-1.0), "written (int)": self.written(0.1), **ezc3d_written()}
        vicon = (ROOT / "tests" / "data" / "pyomeca" / "markers_analogs.c3d").read_bytes()
        self.bases["vicon"] = vicon

    @staticmethod
    def written(scale: float) -> bytes:
        import warnings

        import c3d
        import numpy as np

        writer = c3d.Writer(point_rate=50.0, point_scale=scale, point_units="mm  ")
        rng = np.random.default_rng(3)
        for _ in range(6):
            points = np.zeros((3, 5), np.float32)
            points[:, :3] = rng.uniform(-500, 500, (3, 3))
            writer.add_frames([(points, np.array([[]]))])
        writer.set_point_labels(["A", "B", "C"])
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            writer.write(buf)
        return buf.getvalue()

    def case(self, rng: random.Random) -> Case:
        name = rng.choice(sorted(self.bases))
        data = self.bases[name]
        how = rng.choice(["header", "header", "header field", "parameters", "parameters", "data", "truncated"])
        if how == "header":
            data = flip_bytes(rng, data, 0, 512)
        elif how == "header field":  # a 16-bit word of the header block set to an extreme
            at = rng.randrange(0, 256) * 2
            value = rng.choice([0, 1, 0xFFFF, 0x7FFF, 0x8000, 2])
            data = data[:at] + struct.pack("<H", value) + data[at + 2:]
            how = f"header word {at // 2} = {value:#x}"
        elif how == "parameters":
            data = flip_bytes(rng, data, 512, min(len(data), 512 * rng.choice([2, 4, 8])), rng.choice([1, 2, 4, 16]))
        elif how == "data":
            data = flip_bytes(rng, data, 512 * 2, len(data), 8)
        else:
            data = data[: rng.randrange(len(data))]
        if name == "vicon" and how != "truncated":
            data = data[: rng.choice([len(data), 512 * 20])]
        return Case("c3d", f"{name}: {how}", {"in.c3d": data},
                    ["import", "c3d", "{dir}/in.c3d", "-o", "{dir}/out.npz"], located=False)

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        for _ in range(count):
            yield self.case(rng)


def ezc3d_written() -> dict[str, bytes]:
    """C3D files as ezc3d writes them: one analog channel (a scalar ANALOG:SCALE and OFFSET), no points with
    TRIAL:ACTUAL_START_FIELD of dimensions [2, 1] (as Theia3D writes it), and POINT:UNITS given per point."""
    import tempfile
    import warnings

    import numpy as np

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import ezc3d

    def make(points: int, analogs: int, units: list[str]) -> Any:
        c = ezc3d.c3d()
        c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
        c["parameters"]["POINT"]["UNITS"]["value"] = units
        c["parameters"]["POINT"]["LABELS"]["value"] = [f"M{i}" for i in range(points)]
        xyz = np.ones((4, points, 6))
        xyz[:3] = np.random.default_rng(points).uniform(-500, 500, (3, points, 6))
        c["data"]["points"] = xyz
        if analogs:
            c["parameters"]["ANALOG"]["RATE"]["value"] = [1000.0]
            c["parameters"]["ANALOG"]["LABELS"]["value"] = [f"A{i}" for i in range(analogs)]
            c["data"]["analogs"] = np.zeros((1, analogs, 60))
        return c

    files = {"ezc3d (scalar ANALOG:SCALE)": make(3, 1, ["mm"]), "ezc3d (units per point)": make(3, 0, ["mm"] * 3)}
    theia = make(0, 2, ["mm"])
    theia.add_parameter("TRIAL", "ACTUAL_START_FIELD", [[1], [0]])
    files["ezc3d (no points, Theia3D start field)"] = theia
    out = {}
    with tempfile.TemporaryDirectory() as folder:
        for name, c in files.items():
            path = f"{folder}/f.c3d"
            c.write(path)
            out[name] = Path(path).read_bytes()
    return out


class Trc:
    """The real TRC excerpt's first frames (commas) and the same as tabs, mutated as text."""

    def __init__(self) -> None:
        text = (ROOT / "tests" / "data" / "pyomeca" / "markers.trc").read_text(encoding="utf-8")
        head = text.split("\n")[:14]
        self.bases = {"pyomeca (commas)": "\n".join(head) + "\n",
                      "pyomeca (tabs)": "\n".join(ln.replace(",", "\t") for ln in head) + "\n"}
        self.vocab = sorted({t for b in self.bases.values() for t in tokens(b)} | set(ODD) | set(EXTREME) |
                            {"PathFileType", "DataRate", "NumMarkers", "Units", "NaN", "mm", "m", "ft", "\t"})

    def case(self, rng: random.Random) -> Case:
        name = rng.choice(sorted(self.bases))
        text = mutate_text(rng, self.bases[name], self.vocab)
        return Case("trc", f"mutated {name}", {"in.trc": encode(text)},
                    ["import", "trc", "{dir}/in.trc", "-o", "{dir}/out.npz"])

    def cases(self, rng: random.Random, count: int) -> Iterator[Case]:
        for _ in range(count):
            yield self.case(rng)


GENERATORS: dict[str, Callable[[], Any]] = {"source": Sources, "npz": Npz, "mtake": Mtake, "rig": Rigs,
                                            "bvh": Bvh, "c3d": C3d, "trc": Trc}


def generate(kind: str, seed: int, count: int) -> Iterator[Case]:
    rng = random.Random(f"{kind}:{seed}")
    for case in GENERATORS[kind]().cases(rng, count):
        yield _crafted_fixup(case) if kind == "source" else case


# --- fixtures ----------------------------------------------------------------------------------------

def save_fixture(case: Case, outcome: str, detail: str) -> Path:
    """Keep a failing input: tests/fixtures/fuzz/KIND/DIGEST/ with its files and case.json."""
    where = FIXTURES / case.kind / case.digest()
    if where.exists():
        return where
    (where / "files").mkdir(parents=True)
    for name, data in case.files.items():
        (where / "files" / name).parent.mkdir(parents=True, exist_ok=True)
        (where / "files" / name).write_bytes(data)
    meta = {"name": case.name, "argv": case.argv, "located": case.located, "rewrites": case.rewrites,
            "special": {k: {**v, **({"prefix": base64.b64encode(v["prefix"]).decode()} if "prefix" in v else {})}
                        for k, v in case.special.items()},
            "failed": {"outcome": outcome, "detail": detail[-400:], "date": time.strftime("%Y-%m-%d")}}
    (where / "case.json").write_text(json.dumps(meta, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")
    return where


def fixtures(kind: str) -> Iterator[Case]:
    for where in sorted((FIXTURES / kind).glob("*/case.json")):
        meta = json.loads(where.read_text(encoding="utf-8"))
        folder = where.parent / "files"
        files = {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
        special = {k: {**v, **({"prefix": base64.b64decode(v["prefix"])} if "prefix" in v else {})}
                   for k, v in meta.get("special", {}).items()}
        yield Case(kind, f"fixture {where.parent.name}: {meta['name']}", files, meta["argv"], meta["located"],
                   special, meta.get("rewrites", False))


# --- running one input ---------------------------------------------------------------------------------

class Hang(BaseException):
    """Raised by the interval timer: a BaseException, so `except Exception` in the code under test lets it by."""


def _on_alarm(signum: int, frame: Any) -> None:
    raise Hang


def _make(folder: Path, case: Case) -> dict[str, bytes]:
    for name, data in case.files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    for name, spec in case.special.items():
        path = folder / name
        if spec.get("fifo"):
            os.mkfifo(path)
        elif "symlink" in spec:
            os.symlink(spec["symlink"], path)
        elif spec.get("dir"):
            path.mkdir()
        elif "sparse" in spec:
            with open(path, "wb") as f:
                f.write(spec.get("prefix", b""))
                f.truncate(spec["sparse"])
    return _snapshot(folder)


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every entry under the folder: a regular file's bytes (its size and head, if large), else its kind."""
    out: dict[str, bytes] = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        if path.is_symlink() or not path.is_file():
            out[rel] = b"<special>"
        elif path.stat().st_size > 1 << 24:
            with open(path, "rb") as f:
                out[rel] = b"<large %d>" % path.stat().st_size + f.read(4096)
        else:
            out[rel] = path.read_bytes()
    return out


def run_case(case: Case, scratch: Path) -> dict[str, Any]:
    """One input through `cli.main`, in a fresh folder, with the time limit; what happened, as a dict."""
    from marionette_lang.cli import main

    folder = Path(tempfile.mkdtemp(dir=scratch))
    before = _make(folder, case)
    argv = [a.replace("{dir}", str(folder)) for a in case.argv]
    err, out = io.StringIO(), io.StringIO()
    code: int | None = None
    outcome, detail = "ok", ""
    start = time.monotonic()
    # CPU time (ITIMER_PROF) rather than the clock: on a shared 2-core machine a neighbour's load
    # stretched a 3 s input past 10 s of wall time; a loop that spins still meets this limit, and
    # one that blocks meets the wall-clock one.
    signal.setitimer(signal.ITIMER_PROF, TIME_LIMIT)
    signal.setitimer(signal.ITIMER_REAL, WALL_LIMIT)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main(argv)
    except Hang:
        outcome, detail = "hang", f"no answer in {TIME_LIMIT:g} s of CPU ({time.monotonic() - start:.1f} s wall)"
    except MemoryError:
        outcome, detail = "memory", "MemoryError escaped"
    except RecursionError:
        outcome, detail = "traceback", "RecursionError escaped"
    except SystemExit as exc:
        outcome, detail = "traceback", f"SystemExit({exc.code}) escaped main"
    except BaseException as exc:  # anything escaping main is a bug to report
        outcome, detail = "traceback", "".join(traceback.format_exception_only(type(exc), exc)).strip()
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.setitimer(signal.ITIMER_REAL, 0)
    seconds = time.monotonic() - start
    text = err.getvalue()
    if outcome == "ok":
        after = _snapshot(folder)
        changed = sorted(k for k in before if after.get(k) != before[k])
        added = sorted(set(after) - set(before))
        if code not in (0, 1):
            outcome = "memory" if "MemoryError" in text else ("traceback" if code == 3 else "bad-exit")
            detail = f"exit {code}: " + _last_lines(text)
        elif "Traceback (most recent call last)" in text:
            outcome, detail = "traceback", f"exit {code} but a traceback: " + _last_lines(text)
        elif code == 1 and (added or changed):
            outcome, detail = "output-on-error", f"exit 1 left {added + changed}"
        elif [a for a in added if a.endswith(".tmp") or ".tmp" in a]:
            outcome, detail = "output-on-error", f"a temporary file was left: {added}"
        elif changed and not (case.rewrites and code == 0):
            outcome, detail = "input-changed", f"exit {code} changed {changed}"
        elif code == 1 and not (LOCATED if case.located else NAMED).search(text):
            outcome = "unlocated"
            detail = "exit 1 without a " + ("path:line:col: error[E...]" if case.located else "`path: error`") \
                + " line: " + _last_lines(text)
        else:
            detail = _first_error(text)
    shutil.rmtree(folder, ignore_errors=True)
    return {"kind": case.kind, "name": case.name, "exit": code, "outcome": outcome, "seconds": round(seconds, 3),
            "detail": detail}


def _last_lines(text: str, n: int = 3) -> str:
    lines = [ln for ln in text.strip().split("\n") if ln.strip()]
    return " | ".join(lines[-n:])[-500:]


def _first_error(text: str) -> str:
    m = re.search(r"error(\[E\d{3}\])?", text)
    return m.group(0) if m else ""


def limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def warm_up(scratch: Path) -> None:
    """Import what the commands import and compile std.human and a tracker once, untimed: a cold start
    on a loaded machine takes seconds, and that is no input's doing (nor should a timer interrupt an import)."""
    import importlib

    from marionette_lang.cli import COMMANDS, command_module, main

    for name in COMMANDS:
        with contextlib.suppress(Exception):
            command_module(name)
    for module in ("marionette_lang.interchange.bvh_import", "marionette_lang.interchange.c3d_import",
                   "marionette_lang.interchange.trc_import",
                   "marionette_lang.tracking.solving.pipeline", "marionette_lang.usd.writer", "c3d"):
        with contextlib.suppress(Exception):
            importlib.import_module(module)
    folder = Path(tempfile.mkdtemp(dir=scratch))
    (folder / "case.mar").write_text(TRACKER_SCENE.format(frames="frames 0..3", rest=""), encoding="utf-8")
    (folder / "rig.json").write_text(rig_text(), encoding="utf-8")
    (folder / "t.mtake").write_bytes(Mtake().good(random.Random(0)))
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        main(["check", str(folder / "case.mar")])
    shutil.rmtree(folder, ignore_errors=True)


def worker(kind: str, seeds: list[int], count: int, budget: float, keep: bool, replay: bool) -> int:
    """Print a JSON line per input: the fixtures of `kind`, then `count` inputs per seed (or until `budget`
    seconds have passed). With `keep`, a failing input is saved as a fixture."""
    limit_memory()
    signal.signal(signal.SIGALRM, _on_alarm)
    signal.signal(signal.SIGPROF, _on_alarm)
    os.environ.setdefault("MARIONETTE_FUZZ", "1")
    deadline = time.monotonic() + budget if budget > 0 else None
    with tempfile.TemporaryDirectory(prefix=f"fuzz-{kind}-") as scratch:
        warm_up(Path(scratch))
        streams: list[tuple[str, Iterator[Case]]] = [("fixture", fixtures(kind))] if replay else []
        streams += [(f"seed {seed}", generate(kind, seed, count)) for seed in seeds]
        for label, stream in streams:
            for index, case in enumerate(stream):
                if deadline is not None and time.monotonic() > deadline:
                    return 0
                print(json.dumps({"start": case.name, "kind": kind}), flush=True)
                result = run_case(case, Path(scratch))
                result["where"] = f"{label} #{index}"  # `run KIND --seeds S --count index+1` remakes it
                if result["outcome"] != "ok" and keep and not case.name.startswith(("fixture ", "crafted: ")):
                    result["fixture"] = str(save_fixture(case, result["outcome"], result["detail"]))
                print(json.dumps(result), flush=True)
    return 0


# --- the language server ------------------------------------------------------------------------------

PLACEHOLDER = b"file:///placeholder/doc.mar"  # the open document's URI in kept frames
LSP_DOC = "use std.human\npose wave for human { right_shoulder z 80deg }\n" \
          "scene s { fps 30; frames 0..10; figure b : female_50 { pose wave } }\n"


def frame(body: bytes | dict[str, Any], length: int | str | None = None, extra: bytes = b"") -> bytes:
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    size = len(data) if length is None else length
    return b"Content-Length: " + str(size).encode() + b"\r\n" + extra + b"\r\n" + data


class LspFrames:
    """Hostile frames: lying Content-Lengths, broken headers and JSON, requests with wrong params, and
    valid traffic (didOpen of mutated sources, hover, definition, formatting at odd positions)."""

    def __init__(self, doc_uri: str) -> None:
        self.uri = doc_uri
        self.sources = Sources()

    def one(self, rng: random.Random, rid: str) -> tuple[str, bytes, str | None]:
        """What the frame is, its bytes, and the id of a request that must be answered (None if none)."""
        n = int(rid.rsplit("-", 1)[-1])
        pos = rng.choice([{"line": 0, "character": 0}, {"line": 1, "character": 10}, {"line": -1, "character": -1},
                          {"line": 2**31, "character": 2**31}, {"line": 2**63, "character": 0},
                          {"line": "1", "character": None}, {"line": 1.5, "character": 2}, [], None])
        doc = rng.choice([{"uri": self.uri}, {"uri": "file:///nonexistent/x.mar"}, {"uri": 5}, {"uri": "not a uri"},
                          {"uri": "file:///dev/zero"}, {}, None, "x"])
        method = rng.choice(["textDocument/hover", "textDocument/definition", "textDocument/formatting"])
        params: Any = {"textDocument": doc, "position": pos}
        if method == "textDocument/formatting":
            params = {"textDocument": doc, "options": rng.choice([{"tabSize": 2, "insertSpaces": True}, None, 5])}
        if rng.random() < 0.15:
            params = rng.choice([None, 5, "x", [], [1, 2], {"a": {"b": []}}])
        request = {"jsonrpc": "2.0", "id": rid, "method": method, "params": params}
        table: list[tuple[str, Callable[[], tuple[bytes, str | None]]]] = [
            ("request with odd params", lambda: (frame(request), rid)),
            ("Content-Length 100000000000", lambda: (frame(b"{}", 100000000000), None)),
            ("Content-Length 2**64", lambda: (frame(b"{}", 2**64), None)),
            ("Content-Length negative", lambda: (frame(request, -5), None)),
            ("Content-Length not a number", lambda: (frame(request, "twelve"), None)),
            ("Content-Length too short", lambda: (frame(request, rng.randint(1, 20)), None)),
            ("Content-Length a little too long", lambda: (frame(request, len(json.dumps(request)) + rng.randint(1, 40)),
                                                          None)),
            ("no Content-Length", lambda: (b"Content-Type: x\r\n\r\n" + json.dumps(request).encode(), None)),
            ("a header without a colon", lambda: (frame(request, extra=b"garbage\r\n"), None)),
            ("random bytes", lambda: (bytes(rng.randrange(256) for _ in range(rng.choice([1, 10, 200]))), None)),
            ("JSON broken", lambda: (frame(json.dumps(request).encode()[: rng.randrange(5, 40)]), None)),
            ("JSON not an object", lambda: (frame(rng.choice([b"[]", b"5", b'"x"', b"null", b"[" * 10000])), None)),
            ("JSON not UTF-8", lambda: (frame(b'{"jsonrpc": "2.0", "id": 1, "method": "\xff"}'), None)),
            ("JSON 100000 deep", lambda: (frame(b"[" * 100000 + b"]" * 100000), None)),
            ("no method", lambda: (frame({"jsonrpc": "2.0", "id": rid}), None)),
            ("unknown method", lambda: (frame({"jsonrpc": "2.0", "id": rid, "method": "marionette/nope"}), rid)),
            ("method not a string", lambda: (frame({"jsonrpc": "2.0", "id": rid, "method": 5}), None)),
            ("id an object", lambda: (frame({"jsonrpc": "2.0", "id": {"a": 1}, "method": method, "params": params}),
                                      None)),
            ("notification with odd params", lambda: (frame({"jsonrpc": "2.0", "method": rng.choice(
                ["textDocument/didChange", "textDocument/didOpen", "textDocument/didClose", "textDocument/didSave"]),
                "params": rng.choice([None, 5, {"textDocument": doc}, {"textDocument": {"uri": self.uri},
                                                                       "contentChanges": [{"text": 5}]}])}), None)),
            ("didChange to a mutated source", lambda: (frame({"jsonrpc": "2.0", "method": "textDocument/didChange",
                "params": {"textDocument": {"uri": self.uri, "version": n + 10},
                           "contentChanges": [{"text": mutate_text(rng, LSP_DOC, self.sources.vocab)}]}}), None)),
            ("didChange with a range past the end", lambda: (frame({
                "jsonrpc": "2.0", "method": "textDocument/didChange", "params": {
                    "textDocument": {"uri": self.uri, "version": n + 10},
                    "contentChanges": [{"range": {"start": pos, "end": pos}, "text": "x"}]}}), None)),
            ("a valid hover", lambda: (frame({"jsonrpc": "2.0", "id": rid, "method": "textDocument/hover", "params": {
                "textDocument": {"uri": self.uri}, "position": {"line": 1, "character": 23}}}), rid)),
        ]
        what, make = rng.choice(table)
        data, expect = make()
        return what, data, expect


class LspSession:
    """A real `marionette lsp` subprocess (under the memory limit) and a reader of its messages."""

    def __init__(self, folder: Path) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "marionette_lang", "lsp"], cwd=folder,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     preexec_fn=limit_memory)
        self.buffer = b""
        self.answered: set[str] = set()
        os.set_blocking(self.proc.stdout.fileno(), False)  # type: ignore[union-attr]

    def send(self, data: bytes) -> bool:
        try:
            self.proc.stdin.write(data)  # type: ignore[union-attr]
            self.proc.stdin.flush()  # type: ignore[union-attr]
            return True
        except (BrokenPipeError, OSError):
            return False

    def pump(self, timeout: float) -> None:
        import select

        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            return
        chunk = os.read(self.proc.stdout.fileno(), 1 << 20)  # type: ignore[union-attr]
        if not chunk:
            raise EOFError
        self.buffer += chunk
        while True:
            head, sep, rest = self.buffer.partition(b"\r\n\r\n")
            if not sep:
                return
            size = int(re.search(rb"Content-Length: *(\d+)", head, re.I).group(1))  # type: ignore[union-attr]
            if len(rest) < size:
                return
            message = json.loads(rest[:size])
            self.buffer = rest[size:]
            if "id" in message and ("result" in message or "error" in message):
                self.answered.add(str(message["id"]))

    def wait(self, rid: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while rid not in self.answered:
            left = end - time.monotonic()
            if left <= 0 or self.proc.poll() is not None:
                return rid in self.answered
            try:
                self.pump(left)
            except EOFError:
                return rid in self.answered
        return True

    def request(self, rid: str, method: str, params: Any) -> bytes:
        return frame({"jsonrpc": "2.0", "id": rid, "method": method, "params": params})

    def close(self) -> int | None:
        self.send(self.request("shutdown", "shutdown", None))
        self.wait("shutdown", TIME_LIMIT)
        self.send(frame({"jsonrpc": "2.0", "method": "exit"}))
        with contextlib.suppress(OSError):
            self.proc.stdin.close()  # type: ignore[union-attr]
        try:
            return self.proc.wait(TIME_LIMIT)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            return None


def _lsp_start(folder: Path) -> tuple[LspSession, str]:
    (folder / "doc.mar").write_text(LSP_DOC, encoding="utf-8")
    uri = (folder / "doc.mar").as_uri()
    session = LspSession(folder)
    session.send(session.request("init", "initialize", {"processId": None, "rootUri": folder.as_uri(),
                                                        "capabilities": {}}))
    if not session.wait("init", 60):
        raise RuntimeError("the language server did not answer initialize")
    session.send(frame({"jsonrpc": "2.0", "method": "initialized", "params": {}}))
    session.send(frame({"jsonrpc": "2.0", "method": "textDocument/didOpen", "params": {"textDocument": {
        "uri": uri, "languageId": "marionette", "version": 1, "text": LSP_DOC}}}))
    return session, uri


def retarget(data: bytes, old: bytes, new: bytes) -> bytes:
    """`old` replaced by `new` in a frame, its Content-Length moved by as much, so an honest length stays
    honest and a lie stays the same lie (a frame that does not parse is replaced in as it is)."""
    m = re.match(rb"Content-Length: (\d+)\r\n", data)
    if not m or old not in data:
        return data.replace(old, new)
    delta = (len(new) - len(old)) * data.count(old)
    return b"Content-Length: %d\r\n" % (int(m.group(1)) + delta) + data[m.end():].replace(old, new)


def lsp_cases(seeds: list[int], count: int) -> Iterator[tuple[str, bytes, str | None]]:
    for where in sorted((FIXTURES / "lsp").glob("*/case.json")):
        meta = json.loads(where.read_text(encoding="utf-8"))
        yield f"fixture {where.parent.name}: {meta['name']}", (where.parent / "frame.bin").read_bytes(), meta["expect"]
    frames = LspFrames(PLACEHOLDER.decode())
    for seed in seeds:
        rng = random.Random(f"lsp:{seed}")
        for n in range(count):
            yield frames.one(rng, f"h{seed}-{n}")


def lsp_worker(seeds: list[int], count: int, budget: float, keep: bool) -> int:
    """Hostile frames to one server session (a new one only if it dies): after each, a probe request
    must be answered within the time limit, and a hostile request with an id must be answered too."""
    deadline = time.monotonic() + budget if budget > 0 else None
    with tempfile.TemporaryDirectory(prefix="fuzz-lsp-") as scratch:
        folder = Path(scratch)
        session, uri = _lsp_start(folder)
        for probes, (what, data, expect) in enumerate(lsp_cases(seeds, count)):
            if deadline is not None and time.monotonic() > deadline:
                break
            data = retarget(data, PLACEHOLDER, uri.encode())
            if expect:
                session.answered.discard(expect)
            print(json.dumps({"start": what, "kind": "lsp"}), flush=True)
            start = time.monotonic()
            outcome, detail = "ok", ""
            sent = session.send(data)
            probe = f"probe{probes}"
            sent = sent and session.send(session.request(probe, "textDocument/hover", {
                "textDocument": {"uri": uri}, "position": {"line": 1, "character": 23}}))
            if not sent or not session.wait(probe, TIME_LIMIT):
                dead = session.proc.poll()
                outcome = "crash" if dead is not None else "hang"
                detail = (f"the server exited {dead}" if dead is not None
                          else f"no answer to the next request in {TIME_LIMIT:g} s")
            elif expect and not session.wait(expect, 1.0):
                outcome, detail = "unanswered", "a request got no reply (no JSON-RPC error either)"
            result = {"kind": "lsp", "name": what, "exit": None, "outcome": outcome,
                      "seconds": round(time.monotonic() - start, 3), "detail": detail}
            if outcome != "ok":
                if keep and not what.startswith("fixture "):
                    result["fixture"] = str(_save_lsp(what, retarget(data, uri.encode(), PLACEHOLDER),
                                                      expect, outcome, detail))
                if session.proc.poll() is None:
                    session.proc.kill()
                session.proc.wait()
                session, uri = _lsp_start(folder)  # a fresh session, so one failure does not hide the rest
            print(json.dumps(result), flush=True)
        code = session.close()
        print(json.dumps({"kind": "lsp", "name": "shutdown and exit", "exit": code,
                          "outcome": "ok" if code == 0 else "bad-exit", "seconds": 0.0,
                          "detail": "" if code == 0 else f"the server exited {code} after exit"}), flush=True)
    return 0


def _save_lsp(what: str, data: bytes, expect: str | None, outcome: str, detail: str) -> Path:
    where = FIXTURES / "lsp" / hashlib.sha1(data).hexdigest()[:10]
    if not where.exists():
        where.mkdir(parents=True)
        (where / "frame.bin").write_bytes(data)
        (where / "case.json").write_text(json.dumps({"name": what, "expect": expect, "failed": {
            "outcome": outcome, "detail": detail, "date": time.strftime("%Y-%m-%d")}}, indent=1) + "\n")
    return where


# --- command line ------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="one worker: inputs of one kind, a JSON line each")
    run.add_argument("kind", help="one of " + ", ".join(KINDS) + " (or several, comma-separated, but not lsp)")
    run.add_argument("--seeds", default="0", help="comma-separated seeds")
    run.add_argument("--count", type=int, default=100, help="inputs per seed")
    run.add_argument("--budget", type=float, default=0, help="stop after this many seconds (0: no limit)")
    run.add_argument("--keep", action="store_true", help="save failing inputs under tests/fixtures/fuzz")
    run.add_argument("--no-replay", action="store_true", help="skip the kept fixtures")
    long = sub.add_parser("long", help="`make fuzz`: every kind, other seeds, for a time budget")
    long.add_argument("--budget", type=float, default=float(os.environ.get("FUZZ_BUDGET", "600")),
                      help="seconds in all (default $FUZZ_BUDGET or 600)")
    long.add_argument("--seed", type=int, default=int(os.environ.get("FUZZ_SEED", str(1 + int(time.time()) % 99999))),
                      help="the first seed (default $FUZZ_SEED, or from the clock; `make test` uses 0)")
    args = parser.parse_args(argv)
    if args.command == "run":
        seeds = [int(s) for s in args.seeds.split(",") if s]
        kinds = args.kind.split(",")
        if not set(kinds) <= set(KINDS) or ("lsp" in kinds and len(kinds) > 1):
            parser.error(f"unknown kinds {args.kind!r}")
        if kinds == ["lsp"]:
            return lsp_worker(seeds, args.count, args.budget, args.keep)
        for kind in kinds:
            worker(kind, seeds, args.count, args.budget / len(kinds), args.keep, not args.no_replay)
        return 0
    return long_run(args.budget, args.seed)


def spawn(kind: str, seeds: list[int], count: int, budget: float = 0, keep: bool = False) -> subprocess.Popen[str]:
    argv = [sys.executable, str(Path(__file__).resolve()), "run", kind, "--seeds", ",".join(map(str, seeds)),
            "--count", str(count), "--budget", str(budget)] + (["--keep"] if keep else [])
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def collect(proc: subprocess.Popen[str], kinds: str, timeout: float) -> list[dict[str, Any]]:
    """The worker's results; if it dies or overruns, the input it was on is a failure of its own."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    results: list[dict[str, Any]] = []
    started: dict[str, Any] | None = None
    for line in out.splitlines():
        item = json.loads(line)
        if "start" in item:
            started = item
        else:
            results.append(item)
            started = None
    if started is not None or proc.returncode != 0:
        kind = started["kind"] if started else kinds.split(",")[0]
        results.append({"kind": kind, "name": started["start"] if started else "(the worker)", "exit": None,
                        "outcome": "crash", "seconds": 0.0,
                        "detail": f"the worker died or overran (exit {proc.returncode}): {_last_lines(err)}"})
    return results


def summary(results: list[dict[str, Any]]) -> str:
    by: dict[str, dict[str, int]] = {}
    for r in results:
        counts = by.setdefault(r["kind"], {})
        counts["inputs"] = counts.get("inputs", 0) + 1
        key = r["outcome"] if r["outcome"] != "ok" else f"exit {r['exit']}"
        counts[key] = counts.get(key, 0) + 1
    lines = []
    for kind, c in sorted(by.items()):
        seconds = sum(r["seconds"] for r in results if r["kind"] == kind)
        exits = ", ".join(f"{k} {v}" for k, v in sorted(c.items()) if k.startswith("exit"))
        bad = ", ".join(f"{k} {v}" for k, v in sorted(c.items()) if not k.startswith(("exit", "inputs")))
        lines.append(f"{kind:7} {c['inputs']:5} inputs in {seconds:6.1f} s: {exits}; failures: {bad or 'none'}")
    lines.append(f"total   {len(results):5} inputs, {sum(r['outcome'] != 'ok' for r in results)} failures")
    return "\n".join(lines)


def long_run(budget: float, seed: int) -> int:
    """Every kind at once, two workers at a time, with new seeds, until the budget is spent; failing
    inputs are kept as fixtures."""
    print(f"fuzzing every kind for {budget:g} s from seed {seed} (FUZZ_SEED={seed} repeats this run)", flush=True)
    pending = list(KINDS)
    share = budget / -(-len(pending) // 2)  # two kinds at a time, the budget split between the rounds
    results: list[dict[str, Any]] = []
    while pending:
        batch, pending = pending[:2], pending[2:]
        procs = {k: spawn(k, [seed, seed + 1, seed + 2], 100000, share, keep=True) for k in batch}
        for kind, proc in procs.items():
            results += collect(proc, kind, share + 120)
    print(summary(results))
    for r in results:
        if r["outcome"] != "ok":
            print(f"FAIL {r['kind']}: {r['name']}: {r['outcome']}: {r['detail']}" +
                  (f"\n     kept in {r['fixture']}" if "fixture" in r else ""))
    return 1 if any(r["outcome"] != "ok" for r in results) else 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
