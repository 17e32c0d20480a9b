"""One loop that lexes and parses with lark's own tables, for large files.

lark's LALR parse costs some 5 to 10 µs a token in pure Python, spread over its contextual
lexer, its line counter, its token constructor and its parser state; a file of 100,000
segments (700,000 tokens) took 7 s to check and 14 s to format. `Driver` runs the same
automaton in one function: the same per-state lexers (their compiled patterns, in lark's
order, and their keyword tables), the same parse table and the same reduce callbacks, so the
tokens and trees it makes are lark's (tests/test_drive.py compares them on every fixture).

It has no error path of its own: on any token lark would reject it returns None, and the
caller parses again with lark, whose exception carries the expected tokens and the
interactive parser the diagnostics need. A file that does not parse pays for two parses;
one that does pays for a fraction of one.
"""

from __future__ import annotations

import re
from typing import Any

from lark import Lark, Token
from lark.lexer import UnlessCallback
from lark.parsers.lalr_analysis import Shift

from marionette_lang.grammar.firsts import may_start_with
from marionette_lang.grammar.trees import pass_up

__all__ = ["Driver", "Unsupported"]


class Unsupported(Exception):
    """The parser uses a lark feature `Driver` does not reproduce (or lark's internals moved)."""


# A state lexer as the loop reads it: its first pattern's `match`, any further patterns (lark splits
# a lexer of very many terminals), and what is special about a terminal type, so that an ordinary
# one costs a single lookup: its keyword table (a dict), or IGNORED and NEWLINES bits (an int).
_Lexer = tuple[Any, tuple[Any, ...], dict[str, Any]]
IGNORED, NEWLINES = 1, 2


def _lexer_tables(lexer: Any, blank: str, run: str | None) -> _Lexer:
    """A state lexer's compiled patterns, keyword tables, ignored and newline types. With a blank
    run (`_blank_run`), each pattern also takes the run that follows its match, as the driver
    would skip it at once anyway: one `match` a word instead of two (see `Driver.parse`)."""
    scanner = lexer.scanner  # built on first use
    keywords: dict[str, dict[str, str]] = {}
    for type_, callback in lexer.callback.items():
        if not isinstance(callback, UnlessCallback):
            raise Unsupported(f"a lexer callback on {type_}")
        table: dict[str, str] = {}
        for term in callback.scanner.terminals:
            if term.pattern.flags or term.pattern.type != "str":
                raise Unsupported(f"keyword {term.name} has flags")
            table[term.pattern.value] = term.name
        keywords[type_] = table
    mres = list(scanner._mres)
    if run is not None:
        # `(?:ALTERNATIVES)(?:(?=[BLANKS])RUN)?`: the optional tail cannot change which alternative
        # matches or how far (it always matches, if only empty), and a non-capturing group leaves
        # `lastgroup`, the terminal's name, as it was.
        tail = f"(?:(?=[{re.escape(blank)}])(?:{run}))?"
        mres = [re.compile(f"(?:{mre.pattern}){tail}", mre.flags) for mre in mres]
    special: dict[str, Any] = dict(keywords)
    for type_ in {*lexer.ignore_types, *lexer.newline_types}:
        if type_ in keywords:
            raise Unsupported(f"keywords of an ignored or multi-line terminal {type_}")
        special[type_] = (IGNORED if type_ in lexer.ignore_types else 0) | (
            NEWLINES if type_ in lexer.newline_types else 0)
    return mres[0].match, tuple(mres[1:]), special


def _further(mres: tuple[Any, ...], text: str, pos: int) -> Any:
    """The match of a lexer's further patterns at `pos`, if any."""
    for mre in mres:
        m = mre.match(text, pos)
        if m is not None:
            return m
    return None


class Driver:
    """lark's contextual lexer and LALR parser of `lark`, run as one loop."""

    def __init__(self, lark: Lark) -> None:
        if lark.options.parser != "lalr" or lark.options.lexer != "contextual" or lark.options.postlex:
            raise Unsupported("only lalr with the contextual lexer and no postlexer")
        if lark.options.lexer_callbacks or len(lark.options.start) != 1:
            raise Unsupported("lexer callbacks or several start symbols")
        frontend = lark.parser
        contextual = frontend.lexer
        table = frontend.parser.parser.parse_table
        start = lark.options.start[0]
        callbacks = frontend.parser.parser.callbacks
        if any(isinstance(key, str) for key in callbacks):
            raise Unsupported("token callbacks")
        # Each action as the loop wants it: a shift's next state (an int), or a reduce's
        # (size, callback, goal) (a tuple), so no Rule is hashed or walked per token; symbols as
        # plain str (lark keys some by its Token, whose `==` runs in Python).
        reduces = {rule: (len(rule.expansion), callbacks[rule], str(rule.origin.name))
                   for actions in table.states.values() for action, rule in actions.values() if action is not Shift}
        states = {state: {str(sym): (arg if action is Shift else reduces[arg])
                          for sym, (action, arg) in actions.items()}
                  for state, actions in table.states.items()}
        # Indexed by state number: a list where the numbers are 0..n-1 (as lark gives them), else the dict.
        dense = sorted(states) == list(range(len(states)))
        self._states: Any = [states[i] for i in range(len(states))] if dense else states
        self._start: int = table.start_states[start]
        self._end: int = table.end_states[start]
        self._contextual = contextual.lexers
        self._tables: dict[int, _Lexer] = {}
        # Filled as states are met (lark compiles its lexers lazily too); None where not yet.
        self._lexers: Any = [None] * len(states) if dense else dict.fromkeys(states)
        self._blank, self._run = _blank_run(lark, contextual)


    def parse(self, text: str, keep: list[Token] | None = None, lexed: list[int] | None = None) -> Any:
        """The tree lark's `parse(text)` gives, or None where lark would raise. With `keep`,
        every token the parser was fed is appended to it (as lark's `iter_parse` yields them), and
        with `lexed` the parser state each was lexed in (for `same_tokens`)."""
        states, lexers = self._states, self._lexers
        state = self._start
        state_stack = [state]
        value_stack: list[Any] = []
        push_state, push_value = state_stack.append, value_stack.append
        new_str = str.__new__  # a Token made slot by slot: lark's constructor was a third of the loop
        pos, line, line_start, n, end_state = 0, 1, 0, len(text), self._end
        while True:
            if pos < n:
                lexer = lexers[state]
                if lexer is None:
                    lexer = self._lexer(state)
                match, further, special = lexer
                m = match(text, pos)
                if m is None:
                    m = _further(further, text, pos)
                    if m is None:
                        return None
                type_ = m.lastgroup
                value = m.group(type_)  # the word; the match goes on over the blanks after it
                end = pos + len(value)
                col = pos - line_start + 1
                start_line = line
                how = special.get(type_)
                if how is not None:
                    if how.__class__ is dict:  # a name that may be a keyword
                        type_ = how.get(value, type_)
                    else:
                        if how & NEWLINES:
                            count = value.count("\n")
                            if count:
                                line += count
                                line_start = pos + value.rindex("\n") + 1
                        if how & IGNORED:
                            pos = m.end()
                            continue
                tok = new_str(Token, value)
                tok.type = type_  # one store each: a tuple assignment builds the tuple first
                tok.value = value
                tok.start_pos = pos
                tok.line = start_line
                tok.column = col
                tok.end_line = line
                tok.end_column = end - line_start + 1
                tok.end_pos = end
                pos = m.end()  # past the blanks after the word too: see `_blank_run`
                if keep is not None:
                    keep.append(tok)
                    if lexed is not None:
                        lexed.append(state)
            else:  # the end of input: reduce until the start symbol is accepted
                type_, tok = "$END", None
            while True:
                action = states[state].get(type_)
                if action.__class__ is int:
                    if tok is None:
                        return None
                    state = action
                    push_state(state)
                    push_value(tok)
                    break
                if action is None:
                    return None
                size, callback, goal = action
                if callback is pass_up:  # a unit inlined rule: its child stays where it is
                    del state_stack[-1]
                    state = states[state_stack[-1]][goal]
                    push_state(state)
                    continue
                if size:
                    children = value_stack[-size:]
                    del state_stack[-size:]
                    del value_stack[-size:]
                else:
                    children = []
                push_value(callback(children))
                state = states[state_stack[-1]][goal]
                push_state(state)
                if tok is None and state == end_state:
                    return value_stack[-1]

    def _lexer(self, state: int) -> _Lexer:
        lexer = self._contextual[state]
        tables = self._tables.get(id(lexer))
        if tables is None:
            tables = self._tables[id(lexer)] = _lexer_tables(lexer, self._blank, self._run)
        self._lexers[state] = tables
        return tables

    def same_tokens(self, text: str, tokens: list[Token], states: list[int], loose: str) -> bool:
        """Whether `text` lexes, state by state as `tokens` were lexed (`states` from `parse`), into
        tokens of the same types and texts, `loose` type's texts aside. Then the parser, fed the same
        types, goes through the same states, so its contextual lexer picks these very lexers: `text`
        parses to the tree `tokens` made (their `loose` tokens, separators, are not in trees). A
        lexing pass instead of a parse: `fmt`'s check that the layout kept the meaning."""
        lexers, pos, n, k, count = self._lexers, 0, len(text), 0, len(tokens)
        while pos < n:
            if k == count:
                return False
            state = states[k]
            lexer = lexers[state]
            if lexer is None:
                lexer = self._lexer(state)
            match, further, special = lexer
            m = match(text, pos)
            if m is None:
                m = _further(further, text, pos)
                if m is None:
                    return False
            type_ = m.lastgroup
            pos = m.end()  # past the blanks after the word too
            value = m.group(type_)
            how = special.get(type_)
            if how is not None:
                if how.__class__ is dict:
                    type_ = how.get(value, type_)
                elif how & IGNORED:
                    continue
            want = tokens[k]
            if type_ != want.type or (type_ != loose and value != want.value):
                return False
            k += 1
        return k == count


def _blank_run(lark: Lark, contextual: Any) -> tuple[str, str | None]:
    """The blank characters no terminal but one ignored, line-free terminal can start with, and
    that terminal's pattern. At such a character every state's lexer (each holds the ignored
    terminals) can only match that terminal, so each state's pattern takes the run after a word
    in the same match instead of going round for an ignored token: a third of a typical file's
    matches. ("", None) if none qualify."""
    blanks = " \t\f"
    ignored = set(lark.ignore_tokens)
    newline_types = {t for lexer in contextual.lexers.values() for t in lexer.newline_types}
    chosen = None
    owners: list[str] = []
    for ch in blanks:
        starts = [t for t in lark.terminals if may_start_with(t.pattern.to_regexp(), 0, ch)]
        if len(starts) != 1 or starts[0].name not in ignored or starts[0].name in newline_types:
            continue
        if chosen is not None and starts[0] is not chosen:
            continue  # one run terminal only: keep the first
        chosen = starts[0]
        owners.append(ch)
    if chosen is None:
        return "", None
    return "".join(owners), chosen.pattern.to_regexp()
