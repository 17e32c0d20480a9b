"""The words and token kinds both highlighters share.

`KEYWORDS` must hold every word literal of `grammar/marionette.lark` (tests/test_highlight.py
reads the grammar and checks). Each keyword kind is one Pygments token, and `SCOPES` gives
each token used its one TextMate scope, so the two highlighters colour a file alike.
"""

from __future__ import annotations

from pygments.token import Comment, Error, Keyword, Name, Number, Operator, Punctuation, String, Whitespace
from pygments.token import _TokenType as TokenType

KEYWORDS: dict[TokenType, tuple[str, ...]] = {
    Keyword.Namespace: ("marionette", "use", "as"),
    Keyword.Declaration: ("class", "species", "segment", "pose", "script", "scene", "tracker", "figure", "camera",
                          "style", "track", "light"),
    Keyword.Constant: ("hold",),
    Keyword.Pseudo: ("x", "y", "z"),  # axes
    Keyword: ("for", "stature", "scale", "default", "radius", "root", "parent", "length", "rest", "at", "limit",
              "lock", "unless", "fps", "key", "then", "interpolate", "ease", "calibration", "rate", "filter", "led",
              "derive", "frames", "facing", "play", "from", "walk", "take", "via", "offset", "viewbox", "globe",
              "look", "lon", "lat", "marker", "on", "weight", "label", "up", "add", "blend", "around", "follow",
              "frame", "all", "ids"),
}

# The TextMate scope of each token (".marionette" is appended); Whitespace has none.
SCOPES: dict[TokenType, str] = {
    Comment.Single: "comment.line.number-sign",
    String.Double: "string.quoted.double",
    String.Escape: "constant.character.escape.line-continuation",
    Number.Integer: "constant.numeric.integer",
    Number.Float: "constant.numeric.float",
    Keyword.Type: "keyword.other.unit",
    Keyword.Namespace: "keyword.control.import",
    Keyword.Declaration: "storage.type",
    Keyword.Constant: "constant.language",
    Keyword.Pseudo: "keyword.other.axis",
    Keyword: "keyword.other",
    Operator: "keyword.operator",
    Punctuation: "punctuation",
    Name: "variable.other",
    Name.Variable: "variable.other.member",  # segments, figures, cameras
    Name.Class: "entity.name.type",
    Name.Function: "entity.name.function",
    Name.Namespace: "entity.name.namespace",
    Name.Attribute: "entity.other.attribute-name",
    Name.Constant: "support.constant",
    Name.Builtin: "support.function",
    Error: "invalid.illegal",
}


def scope(token: TokenType) -> str | None:
    """The TextMate scope of a token, None for whitespace."""
    return None if token is Whitespace else f"{SCOPES[token]}.marionette"


def keyword_kind(word: str) -> TokenType | None:
    """The token of a keyword, None for a word that is not one."""
    return next((kind for kind, words in KEYWORDS.items() if word in words), None)
