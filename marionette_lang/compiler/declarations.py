"""The symbol table: every top-level declaration of the loaded files, by kind and key.

Classes and species share one namespace (a figure names either); poses, scripts, scenes and
trackers have their own. Names are scoped by module (compiler.scopes): what a file brings in with
plain `use` shares its namespace; what it brings in `as NAME` is keyed `NAME.decl`. A second
declaration of a name is an error pointing at both.
"""

from __future__ import annotations

from pathlib import Path

from lark import Token, Tree

from marionette_lang.compiler.repeats import check_repeats
from marionette_lang.compiler.scopes import Scopes
from marionette_lang.compiler.source import Loaded
from marionette_lang.compiler.syntax import first_token, head_span
from marionette_lang.compiler.table import KIND_OF, Decl, Table
from marionette_lang.core.diagnostics import Diagnostics


def collect(loaded: Loaded, diags: Diagnostics) -> Table:
    table = Table()
    scopes = Scopes(loaded, table, diags)
    decls: dict[Path, list[tuple[str, Decl]]] = {}
    for path, parsed in zip(loaded.order, loaded.files, strict=True):
        check_repeats(parsed, diags)
        prefix = scopes.home[path].prefix
        own = decls[path] = []
        for item in parsed.tree.children:
            if not isinstance(item, Tree) or item.data not in KIND_OF:
                continue
            tok = first_token(item)
            assert tok is not None
            name = str(tok)
            if name == "rest" and item.data == "pose_decl":
                diags.error("E031", "`rest` is the built-in rest pose and cannot be redefined",
                            head_span(parsed.path, item))
                continue
            if prefix and item.data != "scene_decl":  # the key is the name later stages see, so rename the tree
                item.children[item.children.index(tok)] = tok = Token.new_borrow_pos(tok.type, f"{prefix}.{name}", tok)
            own.append((name, Decl(str(tok), item, parsed.path, head_span(parsed.path, item))))
    scopes.declare(decls)
    for parsed, own in zip(loaded.files, decls.values(), strict=True):
        table.scene_order[parsed.path] = [d.name for _, d in own if table.scene.get(d.name) is d]
    scopes.resolve()
    return table

