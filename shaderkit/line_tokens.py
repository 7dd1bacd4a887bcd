"""The tokens of one code span for ``__LINE__`` rewriting (line_expansion.py), and the span's
lines with the rewritten invocations written back in: same line count, tokens kept apart."""

from __future__ import annotations

import re

_TOKEN = re.compile(r"""
    [ \t\f\v\r]+ | \n | //[^\n]* | /\*.*?(?:\*/|\Z)
  | (?P<t> "(?:\\.|[^"\\\n])*"?
         | [A-Za-z_]\w*
         | \.?\d(?:[eEpP][+-]|[\w.])*
         | \#\#|<<=|>>=|\+\+|--|<<|>>|<=|>=|==|!=|&&|\|\||\^\^|[-+*/%&|^]=
         | \S)
""", re.VERBOSE | re.DOTALL)
_WORD = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.")
_OPERATOR = frozenset("+-*/%<>=!&|^#")
_TIGHT_AFTER = frozenset({"(", "["})
_TIGHT_BEFORE = frozenset({")", "]", ",", ";"})


def span_tokens(text: str, starts_in_comment: bool) -> list[tuple]:
    """(token, line index, start, end) of the code in ``text``: comments skipped, strings kept."""
    pos = line = 0
    if starts_in_comment:
        close = text.find("*/")
        if close < 0:
            return []
        pos = close + 2
        line = text.count("\n", 0, pos)
    out = []
    for m in _TOKEN.finditer(text, pos):
        tok = m.group("t")
        if tok is not None:
            out.append((tok, line, m.start(), m.end()))
        else:
            g = m.group()
            if g == "\n":
                line += 1
            elif g[:2] == "/*":
                line += g.count("\n")
    return out


def write_edits(text: str, toks: list, edits: list, nlines: int) -> list[str]:
    if not edits:
        return text.split("\n")
    parts = []
    last = 0
    for i, j, words in edits:
        start, end = toks[i][2], toks[j][3]
        written = _join(words)
        before = text[start - 1] if start > 0 else " "
        after = text[end] if end < len(text) else " "
        if not written:
            written = " " if _glue(before, after) else ""
        else:
            if _glue(before, written[0]):
                written = " " + written
            if _glue(written[-1], after):
                written += " "
        parts += [text[last:start], written, "\n" * text.count("\n", start, end)]
        last = end
    parts.append(text[last:])
    out = "".join(parts).split("\n")
    assert len(out) == nlines
    return out


def _join(words: list[str]) -> str:
    out = []
    for k, w in enumerate(words):
        if k and ((words[k - 1] not in _TIGHT_AFTER and w not in _TIGHT_BEFORE)
                  or _glue(words[k - 1][-1], w[0])):
            out.append(" ")
        out.append(w)
    return "".join(out)


def _glue(a: str, b: str) -> bool:
    """Would characters ``a`` and ``b`` side by side merge two tokens into one?"""
    return (a in _WORD and b in _WORD) or (a in _OPERATOR and b in _OPERATOR) or (
        a == '"' or b == '"')

