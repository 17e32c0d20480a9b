"""The parser's tables, stored beside the grammar, so a command does not build them at every start.

lark builds its LALR tables and lexers from `marionette.lark` in 0.15 to 0.25 s, more than
`check` of a small file takes otherwise. `tables.json` holds lark's own serialised form of the
built parser (`Lark.memo_serialize`, what `Lark.save` pickles), keyed by the grammar's text, the
options and lark's version: where the key does not match (the grammar edited, lark upgraded), the
parser is built from the grammar as before, only slower. JSON rather than pickle, so loading it
runs no code. `make grammar` (`tables.main`) rewrites it;
tests/test_grammar_tables.py fails while it is stale.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import lark
from lark import Lark
from lark.exceptions import LarkError
from lark.grammar import Rule
from lark.lexer import TerminalDef

from marionette_lang.grammar.trees import PositionedLark

__all__ = ["GRAMMAR", "OPTIONS", "TABLES", "dump", "key", "load"]

GRAMMAR = Path(__file__).with_name("marionette.lark")
TABLES = Path(__file__).with_name("tables.json")
OPTIONS: dict[str, Any] = {"parser": "lalr", "maybe_placeholders": False}


def key(grammar: str) -> str:
    """What the stored tables were built from: lark's version, the options, the grammar's text."""
    text = "\0".join([lark.__version__, json.dumps(OPTIONS, sort_keys=True), grammar])
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def load(grammar: str, path: Path = TABLES) -> Lark | None:
    """The parser of `grammar` from the stored tables, or None where they are missing, unreadable
    or built from something else."""
    try:
        stored = json.loads(path.read_text(encoding="utf-8"), object_hook=_decode)
    except (OSError, ValueError):
        return None
    if not isinstance(stored, dict) or stored.get("key") != key(grammar):
        return None
    try:
        parser = PositionedLark.__new__(PositionedLark)._load(stored["tables"])
    except (LarkError, KeyError, TypeError, ValueError, AttributeError):
        return None  # lark's serialised form moved under the same version: build instead
    parser.ignore_tokens = list(parser.lexer_conf.ignore)  # set by the constructor, not by `_load`
    return parser


def dump(grammar: str) -> str:
    """The text of `tables.json` for `grammar`, built afresh, the same from run to run."""
    built = PositionedLark(grammar, **OPTIONS)
    data, memo = built.memo_serialize([TerminalDef, Rule])
    data["parser"]["parser"] = _canonical(data["parser"]["parser"])
    return json.dumps({"key": key(grammar), "tables": _encode({"data": data, "memo": memo})},
                      sort_keys=True, separators=(",", ":")) + "\n"


def _canonical(table: dict[str, Any]) -> dict[str, Any]:
    """lark's serialised parse table with its numbers made independent of the run: symbols in
    name order, states in the order a walk from the start states meets them (symbols in name
    order). lark numbers both as its sets iterate, which differs from process to process."""
    names = table["tokens"]
    symbols = {old: new for new, old in enumerate(sorted(names, key=lambda i: names[i]))}
    states = table["states"]
    order: dict[int, int] = {}
    queue = [table["start_states"][s] for s in sorted(table["start_states"])]
    for state in queue:
        order.setdefault(state, len(order))
    at = 0
    while at < len(queue):
        actions = states[queue[at]]
        at += 1
        for sym in sorted(actions, key=lambda i: names[i]):
            kind, arg = actions[sym]
            if kind == 0 and arg not in order:  # a shift (or a goto): its target state
                order[arg] = len(order)
                queue.append(arg)
    if len(order) != len(states):
        raise ValueError("a parse state no walk from the start reaches")
    return {
        "tokens": {symbols[i]: names[i] for i in sorted(names, key=lambda i: symbols[i])},
        "states": {order[s]: {symbols[sym]: (kind, order[arg] if kind == 0 else arg)
                              for sym, (kind, arg) in sorted(states[s].items(), key=lambda a: symbols[a[0]])}
                   for s in sorted(states, key=lambda s: order[s])},
        "start_states": {k: order[v] for k, v in sorted(table["start_states"].items())},
        "end_states": {k: order[v] for k, v in sorted(table["end_states"].items())},
    }


def _encode(value: Any) -> Any:
    """JSON keeps neither integer keys nor tuples: tag them, `_decode` undoes it."""
    if isinstance(value, dict):
        if all(isinstance(k, str) for k in value):
            return {k: _encode(v) for k, v in value.items()}
        return {"__int_keys__": [[k, _encode(v)] for k, v in value.items()]}
    if isinstance(value, tuple):
        return {"__tuple__": [_encode(v) for v in value]}
    if isinstance(value, list):
        return [_encode(v) for v in value]
    return value


def _decode(obj: dict[str, Any]) -> Any:
    if len(obj) == 1:
        if "__int_keys__" in obj:
            return {int(k): v for k, v in obj["__int_keys__"]}
        if "__tuple__" in obj:
            return tuple(obj["__tuple__"])
    return obj


def main() -> int:
    """Rewrite `tables.json` (`make grammar`), atomically."""
    text = dump(GRAMMAR.read_text(encoding="utf-8"))
    with tempfile.NamedTemporaryFile("w", encoding="utf-8", dir=TABLES.parent, suffix=".tmp",
                                     delete=False) as tmp:
        tmp.write(text)
    os.chmod(tmp.name, 0o644)
    os.replace(tmp.name, TABLES)
    print(f"wrote {TABLES}")
    return 0
