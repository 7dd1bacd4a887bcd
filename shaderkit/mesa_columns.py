"""Mesa's columns: rebuild a line as Mesa's preprocessor hands it on, to map its column back.

Mesa counts columns in its own preprocessed line: leading whitespace and every run of
whitespace and comments become one space, continuations are joined, macros are expanded with
their bodies' whitespace collapsed (one space for an empty expansion).  ``mesa_position``
rebuilds that line with each character's original (line, column) and snaps to the token the
message names.
"""

from __future__ import annotations

import re


def occurrences(token: str, text: str) -> list[int]:
    """0-based starts of ``token`` in ``text``; identifiers match whole words only."""
    if re.fullmatch(r"\w+", token):
        return [m.start() for m in re.finditer(rf"(?<!\w){re.escape(token)}(?!\w)", text)]
    return [m.start() for m in re.finditer(re.escape(token), text)]


# -- the line as Mesa's preprocessor hands it on ----------------------------------------------

_DEFINE = re.compile(r"\s*#\s*(define|undef)\s+([A-Za-z_]\w*)(\([^)]*\))?(.*)")
_COMMENT_START = re.compile(r"//|/\*")
_TOKEN = re.compile(r"[\s\0]+|[A-Za-z_]\w*|\.?\d[\w.]*|\S")   # whitespace runs, pp-tokens


class LineModel:
    """Per-unit caches: where block comments start, and the #define/#undef events."""

    def __init__(self, unit):
        self.lines = unit.lines
        self.in_comment: list[bool] = []    # does line k (0-based) start inside /* */
        inside = False
        for text in self.lines:
            self.in_comment.append(inside)
            inside = _scan_comment(text, inside)[1]
        self.macro_events: list[tuple[int, str, tuple[str, ...] | None, str | None]] = []
        for k, text in enumerate(self.lines):
            if (m := _DEFINE.match(text)) and not self.in_comment[k]:
                j = k
                while text.endswith("\\") and j + 1 < len(self.lines):  # continued define
                    j += 1
                    text = text[:-1] + " " + self.lines[j]
                m = _DEFINE.match(text)
                params = tuple(p.strip() for p in m[3][1:-1].split(",") if p.strip()) if m[3] else None
                body = None if m[1] == "undef" else _collapse(mask(m[4], False)[0]).strip()
                self.macro_events.append((k + 1, m[2], params, body))

    def macros_at(self, out_line: int) -> dict:
        table: dict = {}
        for line, name, params, body in self.macro_events:
            if line >= out_line:
                break
            if body is None:
                table.pop(name, None)
            else:
                table[name] = (params, body)
        return table

    def logical(self, out_line: int) -> tuple[str, list[tuple[int, int]]]:
        """Masked text of the logical line at ``out_line`` and each char's (line, column)."""
        chars: list[str] = []
        pos: list[tuple[int, int]] = []
        k, inside = out_line - 1, self.in_comment[out_line - 1]
        while k < len(self.lines):
            masked, inside = mask(self.lines[k], inside)
            cont = masked.endswith("\\")
            if cont:
                masked = masked[:-1]
            chars.extend(masked)
            pos.extend((k + 1, c + 1) for c in range(len(masked)))
            k += 1
            if not (inside or cont):
                break
            if inside:
                chars.append("\0")
                pos.append((k, len(self.lines[k - 1]) + 1))
        return "".join(chars), pos


def _scan_comment(text: str, inside: bool) -> tuple[list[tuple[int, int]], bool]:
    """Comment spans [start, end) in one line, and whether the line ends inside /* */."""
    spans, i = [], 0
    while i < len(text):
        if inside:
            j = text.find("*/", i)
            end = len(text) if j < 0 else j + 2
            spans.append((i, end))
            inside, i = j < 0, end
            continue
        m = _COMMENT_START.search(text, i)
        if m is None:
            break
        if m[0] == "//":
            spans.append((m.start(), len(text)))
            break
        inside, i = True, m.start()
    return spans, inside


def mask(text: str, inside: bool) -> tuple[str, bool]:
    """``text`` with comment characters replaced by NUL (same length)."""
    spans, inside = _scan_comment(text, inside)
    chars = list(text)
    for a, b in spans:
        chars[a:b] = "\0" * (b - a)
    return "".join(chars), inside


def _collapse(text: str) -> str:
    return re.sub(r"[\s\0]+", " ", text)


def _expand(tokens: list[tuple[str, int]], macros: dict, off: frozenset = frozenset()):
    """Object- and function-like expansion, far enough to know each result's length."""
    out, i = [], 0
    while i < len(tokens):
        tok, at = tokens[i]
        macro = macros.get(tok) if tok not in off else None
        if macro is None:
            out.append((tok, at))
            i += 1
            continue
        params, body = macro
        end, args = i + 1, []
        if params is not None:
            j = end + (end < len(tokens) and tokens[end][0] == " ")
            if j >= len(tokens) or tokens[j][0] != "(":
                out.append((tok, at))
                i += 1
                continue
            depth, current, end = 0, [], None
            for q in range(j + 1, len(tokens)):
                t = tokens[q][0]
                if t == ")" and depth == 0:
                    args.append(current)
                    end = q + 1
                    break
                if t == "," and depth == 0:
                    args.append(current)
                    current = []
                    continue
                depth += (t == "(") - (t == ")")
                current.append(tokens[q])
            if end is None:
                out.append((tok, at))
                i += 1
                continue
        values = {p: _strip_pairs(_expand(a, macros, off)) for p, a in zip(params or (), args)}
        pieces = []  # (text, offset of each char in the line, or the call's offset)
        for t in _tokens(body):
            pieces.extend(values[t] if t in values else [(t, None)])
        text = "".join(t for t, _ in pieces)
        rescanned = "".join(t for t, _ in _expand([(t, 0) for t in _tokens(text)], macros, off | {tok}))
        if rescanned != text or not text:  # nested expansion: no finer position than the call
            out.append((rescanned or " ", at))   # glcpp leaves one space for an empty expansion
        else:  # characters that came from an argument keep their own place
            offsets = [c for t, a in pieces for c in (range(a, a + len(t)) if a is not None else [None] * len(t))]
            out.append((text, [at if c is None else c for c in offsets]))
        i = end
    return out


def _strip_pairs(expanded: list) -> list:
    """An argument's expansion without outer whitespace, as (text, offset or None) pieces."""
    pieces = [(t, a if isinstance(a, int) else None) for t, a in expanded]
    while pieces and not pieces[0][0].strip():
        pieces.pop(0)
    while pieces and not pieces[-1][0].strip():
        pieces.pop()
    return pieces


def _tokens(text: str) -> list[str]:
    return _TOKEN.findall(text)


def _mesa_view(model: LineModel, out_line: int) -> tuple[str, list[tuple[int, int]], str, list]:
    """(Mesa's text for the logical line, each char's (line, col); masked original, positions)."""
    masked, pos = model.logical(out_line)
    if masked.lstrip(" \t\0").startswith("#"):
        return masked, pos, masked, pos               # directives: glcpp's own raw columns
    tokens = [(" " if m[0][0] in " \t\n\r\f\v\0" else m[0], m.start()) for m in _TOKEN.finditer(masked)]
    view, vpos = [], []
    for tok, at in _expand(tokens, model.macros_at(out_line)):
        view.extend(tok)
        if isinstance(at, list):                      # an expansion with argument characters
            vpos.extend(pos[a] for a in at)
            continue
        own = masked.startswith(tok, at)              # not an expansion: chars keep their place
        vpos.extend(pos[at + c] if own else pos[at] for c in range(len(tok)))
    return "".join(view), vpos, masked, pos


def mesa_position(model: LineModel, out_line: int, column: int, token: str | None):
    _, vpos, masked, pos = _mesa_view(model, out_line)
    if not vpos:
        return out_line, None
    guess = vpos[min(max(column, 1), len(vpos)) - 1]
    if not token:
        return guess
    first: dict = {}                                  # original position -> its column in Mesa's text
    for k, p in enumerate(vpos):
        first.setdefault(p, k + 1)
    ident = re.match(r"[A-Za-z_]\w*", token)          # `texture(vec4, vec2)' -> texture
    for candidate in filter(None, (token, ident and ident[0])):
        hits = [(abs(first[pos[s]] - column), s) for s in occurrences(candidate, masked)
                if pos[s] in first]
        if hits:                                      # the occurrence nearest the reported column
            return pos[min(hits)[1]]
    return guess
