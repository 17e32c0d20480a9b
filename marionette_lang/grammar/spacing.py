"""Whether two texts differ only in spacing that no token can see: `fmt`'s meaning check, in C.

The formatter moves words, never changes them: its output differs from its input in blanks,
newlines and the placement of comments. `same_spacing(a, b)` says two texts lex to the same
tokens (types and texts, separators' texts aside) when, strings and comments kept verbatim and
in order, the rest is equal once normalised by three literal substitutions:

- blanks (spaces, tabs) after a newline or `;` are dropped: a separator's indentation;
- any other run of blanks keeps its first character: one blank ends a word as well as ten;
- a run of newlines keeps one, unless the first ends a line continuation (`\\`): blank lines
  are one separator.

Why that is exact for this grammar, checked by `applies` on the loaded parser itself: every
terminal but the five below holds none of ``SPECIAL`` and reads nothing past its own match (no
anchor, boundary or lookaround), so its match at a position depends only on the text up to the
next blank, separator or quote, which the normalisation keeps; and the five are known patterns:
strings and comments (verbatim), the blank run (kept as its first character, or dropped where it
can only be a separator's tail), separators (`\\n` or `;` and their indentation, repeated, so a
run of newlines lexes as one), and the line continuation (its newline is never merged). Texts
with a carriage return are not compared here. When the grammar does not satisfy this, or the
normalised texts differ, `fmt` falls back to re-lexing its output (`Driver.same_tokens`).
"""

from __future__ import annotations

import re
from functools import lru_cache

from lark import Lark

from marionette_lang.grammar.firsts import may_contain

__all__ = ["applies", "same_spacing"]

SPECIAL = ' \t\f\r\n;"#\\'  # the characters only the five known terminals may hold
STRING, COMMENT = '"[^"\n]*"', "#[^\n]*"  # kept verbatim, whatever the parser does with them
SEPARATOR = "(?:(?:#[^\n]*)?(?:\r?\n|;)[ \t]*)+"  # a terminal the trees drop (its name starts with `_`)
BLANKS, CONTINUATION = "[ \t\x0c]+", "\\\\\r?\n"  # ignored
KNOWN = frozenset({STRING, COMMENT, SEPARATOR, BLANKS, CONTINUATION})

_VERBATIM = re.compile(r'("[^"\n]*"|#[^\n]*)')  # strings and comments, as the lexer reads them
# Each substitution starts with a literal character, which the regular expression engine finds
# at C speed, and puts back a literal text; in this order (a separator's indentation goes before
# runs collapse, so a form feed after a newline, which no separator takes, stays visible).
_STEPS = [(re.compile(pattern), keep) for pattern, keep in [
    ("\n[ \t]+", "\n"), (";[ \t]+", ";"), (" [ \t\f]+", " "), ("\t[ \t\f]+", "\t"), ("\f[ \t\f]+", "\f")]]
_BLANK_LINES = re.compile(r"(?<!\\)\n\n+")  # the slow form, for texts with a line continuation


@lru_cache(maxsize=4)
def applies(lark: Lark) -> bool:
    """Whether `lark`'s terminals are the five known patterns and words that hold none of
    `SPECIAL` and look no further than their match (see the module's docstring)."""
    found: set[str] = set()
    ignored = set(lark.lexer_conf.ignore)
    for term in lark.terminals:
        pattern = term.pattern.to_regexp()
        if pattern in KNOWN:
            if term.pattern.flags or (pattern in (BLANKS, CONTINUATION) and term.name not in ignored) or (
                    pattern == SEPARATOR and not term.name.startswith("_")):
                return False  # a blank run or a separator whose text a tree would hold
            found.add(pattern)
        elif term.pattern.flags or any(may_contain(pattern, 0, ch) for ch in SPECIAL):
            return False
    return found == KNOWN


def normal(text: str) -> tuple[list[str], str]:
    """The strings and comments of `text` in order, and the rest normalised, its pieces joined by
    `"` (which no step matches across)."""
    pieces = _VERBATIM.split(text)
    rest = '"'.join(pieces[0::2])
    for pattern, keep in _STEPS:
        rest = pattern.sub(keep, rest)
    if "\\\n" in rest:
        rest = _BLANK_LINES.sub("\n", rest)
    else:
        while "\n\n" in rest:
            rest = rest.replace("\n\n", "\n")
    return pieces[1::2], rest


def same_spacing(a: str, b: str) -> bool:
    """Whether `a` and `b` lex alike by the argument above (call only where `applies`)."""
    if "\r" in a or "\r" in b:
        return False
    return normal(a) == normal(b)
