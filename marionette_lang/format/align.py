"""Output lines, and the two kinds of alignment: columns of cells, and trailing comments.

Cells are aligned gofmt-style but by kind: a column holds the cells that have the same kind
(`parent`, `rest`, `then`, ...) after the same kinds before them, so in a class a `limit`
that follows `radius` directly does not widen the `rest` column of its neighbours, and the
`limit`s after a `rest` still line up with each other.
"""

from __future__ import annotations

from dataclasses import dataclass

INDENT = "  "
COMMENT_GAP = 2  # spaces between code and a trailing comment, at least


@dataclass
class Line:
    depth: int
    text: str = ""
    comment: str | None = None  # a trailing comment
    blank: bool = False  # a blank line comes before this one
    cells: list[tuple[str, str]] | None = None  # (kind, text) of a statement awaiting alignment


def align_cells(rows: list[list[tuple[str, str]]]) -> list[str]:
    """Each row's cells joined by one space, padded so that cells of one column line up.

    Rows are a trie of cell kinds: at each column, rows that reached it together and have the
    same kind there share a width (the widest such cell that is not its row's last; a last
    cell is never padded)."""
    out: list[list[str]] = [[] for _ in rows]
    sizes = [len(row) for row in rows]
    stack: list[tuple[list[int], int]] = [(list(range(len(rows))), 0)]
    while stack:
        members, col = stack.pop()
        after = col + 1
        groups: dict[str, list[int]] = {}
        for m in members:
            if sizes[m] > col:
                kind = rows[m][col][0]
                group = groups.get(kind)
                if group is None:
                    groups[kind] = [m]
                else:
                    group.append(m)
        for group in groups.values():
            going = [m for m in group if sizes[m] > after]
            if going:
                cells = [rows[m][col][1] for m in going]
                width = max(map(len, cells))
                for m, cell in zip(going, cells, strict=True):
                    out[m].append(cell.ljust(width))
                stack.append((going, after))
            if len(going) < len(group):  # rows whose last cell this is: never padded
                for m in group:
                    if sizes[m] == after:
                        out[m].append(rows[m][col][1])
    return [" ".join(parts) for parts in out]


def render(lines: list[Line]) -> str:
    """The file's text: indentation, blank lines, and trailing comments aligned over runs of
    consecutive lines at one depth that all have one."""
    codes = [INDENT * ln.depth + ln.text for ln in lines]
    column = [0] * len(lines)
    i = 0
    while i < len(lines):
        if lines[i].comment is None:
            i += 1
            continue
        j = i
        while (j + 1 < len(lines) and lines[j + 1].comment is not None and not lines[j + 1].blank
               and lines[j + 1].depth == lines[i].depth):
            j += 1
        width = max(len(codes[k]) for k in range(i, j + 1)) + COMMENT_GAP
        for k in range(i, j + 1):
            column[k] = width
        i = j + 1
    out: list[str] = []
    for k, ln in enumerate(lines):
        if ln.blank and out:
            out.append("")
        out.append(codes[k] if ln.comment is None else codes[k].ljust(column[k]) + ln.comment)
    return "".join(s + "\n" for s in out)
