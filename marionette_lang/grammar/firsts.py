"""Which characters a terminal's regular expression can start with, or hold anywhere, read from
Python's own parse of the pattern: the driver's proof that a blank can only begin the ignored blank
run, and grammar/spacing.py's that no other word can hold a blank, a separator or a quote.

Conservative by construction: anything it does not recognise counts as "may start with
anything", so the driver's shortcut is only ever taken where it is exact.
"""

from __future__ import annotations

import re
from typing import Any

try:  # Python's regular expression parser (sre_parse, re._parser since 3.11)
    import re._parser as _sre
    from re._constants import (
        ANY,
        AT,
        BRANCH,
        CATEGORY,
        CATEGORY_DIGIT,
        CATEGORY_NOT_SPACE,
        CATEGORY_NOT_WORD,
        CATEGORY_SPACE,
        CATEGORY_WORD,
        IN,
        LITERAL,
        MAX_REPEAT,
        MIN_REPEAT,
        NEGATE,
        NOT_LITERAL,
        RANGE,
        SUBPATTERN,
    )
except ImportError:  # pragma: no cover - another Python: no shortcut
    _sre = None

__all__ = ["may_contain", "may_start_with"]

_CATEGORIES: dict[Any, re.Pattern[str]] = {}
if _sre is not None:
    _CATEGORIES = {CATEGORY_DIGIT: re.compile(r"\d"), CATEGORY_SPACE: re.compile(r"\s"),
                   CATEGORY_WORD: re.compile(r"\w"), CATEGORY_NOT_SPACE: re.compile(r"\S"),
                   CATEGORY_NOT_WORD: re.compile(r"\W")}


class _Unknown(Exception):
    """An operator this reading does not follow: assume the pattern may start with anything."""


def may_start_with(pattern: str, flags: int, ch: str) -> bool:
    """Whether some match of `pattern` (compiled with `flags`) can begin with `ch`; True when unsure
    (an unrecognised construct, a flag that changes matching, or a pattern that may match empty)."""
    if _sre is None or flags & (re.IGNORECASE | re.VERBOSE):
        return True
    try:
        can, nullable = _seq(list(_sre.parse(pattern, flags)), ord(ch))
    except (_Unknown, re.error, TypeError, ValueError):
        return True
    return can or nullable


def may_contain(pattern: str, flags: int, ch: str) -> bool:
    """Whether some match of `pattern` can hold `ch` anywhere, or its matching look at text around
    it without taking it (an anchor, a word boundary, a lookaround); True when unsure."""
    if _sre is None or flags & (re.IGNORECASE | re.VERBOSE):
        return True
    try:
        return _holds(list(_sre.parse(pattern, flags)), ord(ch))
    except (_Unknown, re.error, TypeError, ValueError):
        return True


def _holds(items: list[tuple[Any, Any]], code: int) -> bool:
    for op, arg in items:
        if op in (LITERAL, NOT_LITERAL, ANY, IN):
            if _item(op, arg, code)[0]:
                return True
        elif op is SUBPATTERN:
            _group, add_flags, del_flags, sub = arg
            if add_flags or del_flags:
                raise _Unknown("inline flags")
            if _holds(list(sub), code):
                return True
        elif op in (MAX_REPEAT, MIN_REPEAT):
            if _holds(list(arg[2]), code):
                return True
        elif op is BRANCH:
            if any(_holds(list(b), code) for b in arg[1]):
                return True
        else:  # AT (anchors, boundaries), lookarounds, back references: they read past the word
            raise _Unknown(str(op))
    return False


def _seq(items: list[tuple[Any, Any]], code: int) -> tuple[bool, bool]:
    """(may the sequence start with `code`, may it match the empty string)."""
    for op, arg in items:
        can, nullable = _item(op, arg, code)
        if can:
            return True, False
        if not nullable:
            return False, False
    return False, True


def _item(op: Any, arg: Any, code: int) -> tuple[bool, bool]:
    if op is LITERAL:
        return arg == code, False
    if op is NOT_LITERAL:
        return arg != code, False
    if op is ANY:
        return code != 10, False
    if op is IN:
        return _in(arg, code), False
    if op is AT:
        return False, True
    if op is SUBPATTERN:
        _group, add_flags, del_flags, sub = arg
        if add_flags or del_flags:
            raise _Unknown("inline flags")
        return _seq(list(sub), code)
    if op in (MAX_REPEAT, MIN_REPEAT):
        low, _high, sub = arg
        can, nullable = _seq(list(sub), code)
        return can, nullable or low == 0
    if op is BRANCH:
        _, branches = arg
        results = [_seq(list(b), code) for b in branches]
        return any(c for c, _ in results), any(n for _, n in results)
    raise _Unknown(str(op))


def _in(members: list[tuple[Any, Any]], code: int) -> bool:
    negate = bool(members) and members[0][0] is NEGATE
    hit = False
    for op, arg in members[1:] if negate else members:
        if op is LITERAL:
            hit = hit or arg == code
        elif op is RANGE:
            hit = hit or arg[0] <= code <= arg[1]
        elif op is CATEGORY and arg in _CATEGORIES:
            hit = hit or _CATEGORIES[arg].match(chr(code)) is not None
        else:
            raise _Unknown(str(op))
    return hit != negate
