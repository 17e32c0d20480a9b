"""Lay a parsed file out as lines: statements, blocks, comments and blank lines.

Nothing here knows a statement by name. A statement is any item of a block (or of the file);
its cells start at each child node and at each keyword or operator that follows a name or a
value (`then 12`, `-> left_arm`), so a keyword and what it introduces stay together. A brace
pair is a block: it stays on one line if it was written on one line (no newline, `;` or comment
inside), and otherwise holds one item per line, indented. New syntax therefore lays out by the
same rules with no change here.
"""

from __future__ import annotations

from dataclasses import dataclass

from marionette_lang.format.align import Line, align_cells
from marionette_lang.format.model import Node, Source

_NO_SPACE_BEFORE = frozenset({",", ")", ".", ".."})
_NO_SPACE_AFTER = frozenset({"(", ".", ".."})
_GLUED = _NO_SPACE_BEFORE | _NO_SPACE_AFTER  # the texts `_glue` may join without a space ("(" included)


@dataclass
class Block:
    """A brace pair and the items between them."""

    open: int
    close: int
    items: list[Node | int]


Atom = int | Block


def _glue(before: str, after: str) -> str:
    if after in _NO_SPACE_BEFORE or before in _NO_SPACE_AFTER:
        return ""
    if after == "(" and before not in ("=", ",", "->"):
        return ""  # a call: mid(left_hip, right_hip)
    return " "


def _join(words: list[str]) -> str:
    """Token texts on one line, a space between each two unless `_glue` says otherwise."""
    if _GLUED.isdisjoint(words):
        return " ".join(words)
    text, last = words[0], words[0]
    for word in words[1:]:
        text += _glue(last, word) + word
        last = word
    return text


class Layout:
    def __init__(self, src: Source) -> None:
        self.src = src

    def file(self) -> list[Line]:
        return self.block(self.src.root.parts, 0, len(self.src.tokens), top=True)

    # ---- blocks -------------------------------------------------------------------------

    def block(self, items: list[Node | int], depth: int, close: int, *, top: bool = False) -> list[Line]:
        """The items of a block (or the file) with their comments; `close` is the index of the
        closing brace (or of the end of the file), whose leading comments end the block."""
        src = self.src
        lines: list[Line] = []
        rows: dict[str, list[Line]] = {}
        leading, blank, trailing, has_brace = src.leading, src.blank, src.trailing, src.has_brace
        for n, item in enumerate(items):
            first = item if isinstance(item, int) else item.first
            notes = leading.get(first)
            if notes:
                lines += [Line(depth, note.text, blank=note.blank) for note in notes]
            if not top and item.__class__ is Node and not has_brace(first, item.last):  # `statement`, inlined
                head = Line(depth, "", trailing.get(item.last), first in blank, self._flat_cells(item))
                group = rows.get(item.data)
                if group is None:
                    group = rows[item.data] = []
                group.append(head)
                lines.append(head)
                continue
            body = self.statement(item, depth)
            head = body[0]
            head.blank = first in blank
            if top and n and (self._braced(item) or self._braced(items[n - 1])):
                (lines[-len(notes)] if notes else head).blank = True  # one blank line between top-level blocks
            if head.cells is not None:  # top-level statements are not aligned with each other
                kind = str(n) if top else item.data if isinstance(item, Node) else ""
                group = rows.get(kind)
                if group is None:
                    group = rows[kind] = []
                group.append(head)
            if len(body) == 1:
                lines.append(head)
            else:
                lines += body
        lines += [Line(depth, note.text, blank=note.blank) for note in src.leading.get(close, [])]
        if lines:
            lines[0].blank = False
        for group in rows.values():
            for line, text in zip(group, align_cells([ln.cells or [] for ln in group]), strict=True):
                line.text = text
        return lines

    def _braced(self, item: Node | int) -> bool:
        return isinstance(item, Node) and any(self.src.punct(i, "{") for i in range(item.first, item.last + 1))

    # ---- statements -----------------------------------------------------------------------

    def statement(self, item: Node | int, depth: int) -> list[Line]:
        """One line with cells for a statement with no broken block, else its lines."""
        if isinstance(item, int):
            return [Line(depth, self.src.text(item), self.src.trailing.get(item), cells=[("", self.src.text(item))])]
        if not self.src.has_brace(item.first, item.last):
            return [Line(depth, comment=self.src.trailing.get(item.last), cells=self._flat_cells(item))]
        cells = self.cells(item)
        atoms = [a for _, cell in cells for a in cell]
        if not any(self._broken(a) for a in atoms):
            texts = [(kind, self.inline(cell)) for kind, cell in cells]
            return [Line(depth, comment=self.src.trailing.get(item.last), cells=texts)]
        return self.broken(atoms, depth)

    def cells(self, node: Node) -> list[tuple[str, list[Atom]]]:
        """Split a statement's parts into cells, each with its kind: a child node's rule name,
        a keyword's text, "" for the head."""
        src = self.src
        out: list[tuple[str, list[Node | int]]] = []
        parts = node.parts
        i = 0
        while i < len(parts):
            part = parts[i]
            starts = i > 0 and not src.keyword(parts[i - 1]) and (isinstance(part, Node) or src.keyword(part))
            if not out or starts:
                kind = "" if not out else part.data if isinstance(part, Node) else src.text(part)
                out.append((kind, []))
            end = self._match(parts, i) if src.punct(part, "{") else None
            end = i if end is None else end
            out[-1][1].extend(parts[i:end + 1])
            i = end + 1
        return [(kind, self.atoms(cell)) for kind, cell in out]

    def _flat_cells(self, node: Node) -> list[tuple[str, str]]:
        """`cells` and `inline` at once for a statement with no braces, as most are: each child
        node is its tokens first..last, and the cells are their texts joined."""
        src = self.src
        texts, keywords = src.texts, src.keywords
        cells: list[tuple[str, str]] = []
        kind, words = "", []
        after_word = False  # the part before was no keyword: a node or keyword here starts a cell
        for part in node.ranges():
            if part.__class__ is int:
                keyword = part in keywords
                if after_word and keyword:
                    cells.append((kind, _join(words)))
                    kind, words = texts[part], [texts[part]]  # type: ignore[index]
                else:
                    words.append(texts[part])  # type: ignore[index]
                after_word = not keyword
                continue
            data, first, last = part  # type: ignore[misc]
            run = texts[first:last + 1]
            if after_word:
                cells.append((kind, _join(words)))
                kind, words = data, run
            else:
                words += run
            after_word = True
        cells.append((kind, _join(words)))
        return cells

    def atoms(self, parts: list[Node | int]) -> list[Atom]:
        """Tokens and blocks, child nodes flattened."""
        out: list[Atom] = []
        i = 0
        while i < len(parts):
            part = parts[i]
            end = self._match(parts, i) if self.src.punct(part, "{") else None
            if end is not None:
                out.append(Block(parts[i], parts[end], parts[i + 1:end]))  # type: ignore[arg-type]
                i = end + 1
                continue
            if isinstance(part, Node):
                out += self.atoms(part.parts)
            else:
                out.append(part)
            i += 1
        return out

    def _match(self, parts: list[Node | int], i: int) -> int | None:
        """The index of the `}` closing the `{` at `parts[i]`, among the same node's own tokens."""
        depth = 0
        for j in range(i, len(parts)):
            if self.src.punct(parts[j], "{"):
                depth += 1
            elif self.src.punct(parts[j], "}"):
                depth -= 1
                if depth == 0:
                    return j
        return None

    def _broken(self, atom: Atom) -> bool:
        """Whether a block is laid out over several lines: it was, and it is not empty."""
        if not isinstance(atom, Block):
            return False
        src = self.src
        return src.broken(atom.open, atom.close) and bool(atom.items or src.leading.get(atom.close))

    # ---- text -----------------------------------------------------------------------------

    def inline(self, atoms: list[Atom]) -> str:
        out, last = "", ""
        for atom in atoms:
            first, text, _ = self._piece(atom)
            out += (_glue(last, first) if out else "") + text
            last = self._last_text(atom)
        return out

    def _piece(self, atom: Atom) -> tuple[str, str, int]:
        """An atom's first token text, its text on one line, its last token index."""
        if isinstance(atom, int):
            return self.src.text(atom), self.src.text(atom), atom
        inner = " ".join(self.inline(self.atoms([item])) for item in atom.items)
        return "{", "{ " + inner + " }" if inner else "{}", atom.close

    def _last_text(self, atom: Atom) -> str:
        return self.src.text(atom) if isinstance(atom, int) else "}"

    def broken(self, atoms: list[Atom], depth: int) -> list[Line]:
        """A statement holding a block over several lines: `head {`, the items, `} rest`."""
        src = self.src
        lines: list[Line] = []
        text, last, last_text = "", -1, ""
        for atom in atoms:
            if self._broken(atom):
                assert isinstance(atom, Block)
                text += (_glue(last_text, "{") if text else "") + "{"
                lines.append(Line(depth, text, src.trailing.get(atom.open)))
                lines += self.block(atom.items, depth + 1, atom.close)
                text, last, last_text = "}", atom.close, "}"
                continue
            first, piece, last = self._piece(atom)
            text += (_glue(last_text, first) if text else "") + piece
            last_text = self._last_text(atom)
        lines.append(Line(depth, text, src.trailing.get(last)))
        return lines
