"""``__LINE__`` in code, written as the number the source means there, through macros too.

The flattened text moves code (removed lines, injected defines, included files, a source's own
``#line``), so a driver that expands ``__LINE__`` itself counts flattened lines.  Where a code
line can reach ``__LINE__`` -- written in it, or through a macro body, object- or function-like,
through chains, arguments and ``##`` -- the walk expands that macro invocation here, with the
macro table at that point, and writes its expansion with the numbers in::

    #define AT(x) (x + __LINE__)        kept as it is
    const int M = AT(                   const int M = (1 + 9);
    1                                   (empty: the invocation's lines stay lines)
    );                                  ;

Line structure never changes (an invocation over several lines leaves its other lines empty),
and only invocations whose expansion evaluates ``__LINE__`` are rewritten: every other token
stays as written.  The numbers follow glslang (the oracle): ``__LINE__`` from a macro body is
the line the scanner has reached when it is expanded -- the invocation's name for an object-like
macro, its closing parenthesis for a function-like one (an argument is expanded after the whole
call is read) -- while ``__LINE__`` written in an argument is the line it was read on (or the
scanner's line when it is read again, as an argument of a call inside the argument).  Numbers
count from the file's last ``#line N`` (``N`` names the next line from GLSL 330 and in ES,
``N + 1`` below).

Left to the driver, marked so identity keeps every line position (``KEPT``): an invocation we
cannot write out exactly (a self-referencing macro, whose painted name the driver would expand
again; a function-like name that would meet a ``(`` it did not meet in the source; a call cut
by a directive or a ``\\`` continuation; an expansion error; a code span past 50,000 tokens of
expansion, from there on).  Injected ``-D`` values and undecided names stay names, as the
driver expands them the same way; a rewrite that reads a macro an undecided group left unknown
is marked ``UNSURE`` (the residual then resolves keys one by one).  Walks with no macro
reaching ``__LINE__`` pay one set lookup per directive.
"""

from __future__ import annotations

import re
from collections import deque

from .expr import UNKNOWN, Macro, MacroTable
from .source import CodeSpan, FileScan

# Marks in the walk's macro table: not identifiers, so no source can name them.  They live in
# the table because everything that saves, restores or replays a walk's state keeps the table:
# a kept group's branches (conditionals.py) and the expansion memo (memo.py), whose recordings
# then read ``SEEN`` as an input.  Presence is what counts (a kept group may leave UNKNOWN).
SEEN = " __LINE__ can be reached through a macro"
KEPT = " __LINE__ is left to the driver"
UNSURE = " __LINE__ numbers depend on undecided macros"
DECLARED = " unknown by request: "   # + a name the caller marked unknown (not left so by a group)


class _Mark:
    def __repr__(self) -> str:
        return "MARK"


MARK = _Mark()

_IDENT = re.compile(r"[A-Za-z_]\w*\Z")
_IDENTS = re.compile(r"[A-Za-z_]\w*")
_DEFINE_NAME = re.compile(r"\s*([A-Za-z_]\w*)")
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
MAX_TOKENS = 50_000   # per code span: rewriting stops there, the rest is left to the driver


def body_reaches_line(body) -> bool:
    """Can a macro with these replacement tokens produce ``__LINE__`` by itself?  ``##`` with
    a piece of the name (``__LI ## NE__``) counts; arguments pasted into it do not."""
    if "__LINE__" in body:
        return True
    return "##" in body and any(t != "##" and t in "__LINE__" for t in body)


# -- the walk's side --------------------------------------------------------------------------
def span_lines(walk, scan: FileScan, instance: int, span: CodeSpan) -> list[str]:
    """The lines the walk writes for ``span``: as they are, or with ``__LINE__`` written in."""
    lines = scan.lines[span.start:span.end]
    defs = walk.table.defs
    direct = scan.line_macro_lines
    has_direct = any(span.start <= k < span.end for k in direct) if direct else False
    if not has_direct and not (SEEN in defs and _may_reach(walk, _span_names(scan, span))):
        return lines
    first, number = walk.line_numbering.get(instance, (0, 1))
    numbers = [number + span.start + k - first for k in range(len(lines))]
    unsure = instance in walk.uncertain_numbering
    if any(line.endswith("\\") for line in lines):
        # a continuation joins lines before tokens: left to the driver, as before (numbers by
        # physical line for __LINE__ written in the code)
        defs[KEPT] = MARK
        if unsure:
            defs[UNSURE] = MARK
        return [_LINE_WORD.sub(str(numbers[k]), text) if "__LINE__" in text else text
                for k, text in enumerate(lines)]
    rewriter = _Rewriter(walk)
    out = rewriter.rewrite(lines, span.starts_in_comment, numbers)
    if rewriter.declined:
        defs[KEPT] = MARK
    if rewriter.unsure or (unsure and rewriter.evaluated):
        defs[UNSURE] = MARK
    return out


_LINE_WORD = re.compile(r"(?<![\w])__LINE__(?![\w])")


def kept_condition(walk, text: str) -> None:
    """A conditional the driver evaluates: with ``__LINE__`` in reach, positions matter."""
    defs = walk.table.defs
    if "__LINE__" in text or (SEEN in defs and _may_reach(walk, set(_IDENTS.findall(text)))):
        defs[KEPT] = MARK


def defined_names(scans) -> frozenset[str]:
    """Every name a ``#define`` of these scans defines (dead branches too)."""
    names = set()
    for scan in scans:
        for it in scan.items:
            if it.__class__ is not CodeSpan and it.name == "define":
                m = _DEFINE_NAME.match(it.rest)
                if m:
                    names.add(m.group(1))
    return frozenset(names)


def _span_names(scan: FileScan, span: CodeSpan) -> frozenset:
    key = ("__LINE__ names", span.start)
    names = scan.memo.get(key)
    if names is None:
        names = scan.memo[key] = frozenset(_IDENTS.findall("\n".join(scan.lines[span.start:span.end])))
    return names


def _may_reach(walk, names) -> bool:
    """Does any of ``names`` name a macro that can reach ``__LINE__`` now (or one an undecided
    group left unknown, which might)?  Every name is looked up through the table, so the
    expansion memo records what the answer depends on."""
    lookup = walk.table.lookup
    todo = list(names)
    seen = set(todo)
    while todo:
        name = todo.pop()
        m = lookup(name)
        if m is None:
            continue
        if m is UNKNOWN:
            if _undecided(walk, name):
                return True
            continue
        if not isinstance(m, Macro):
            continue
        body = m.body
        if "__LINE__" in body or "##" in body:
            return True
        params = m.params or ()
        for tok in body:
            if tok not in seen and tok not in params and (tok[0].isalpha() or tok[0] == "_"):
                seen.add(tok)
                todo.append(tok)
    return False


def _undecided(walk, name: str) -> bool:
    """Is ``name`` (unknown to the table) unknown because an undecided group changed it, so that
    a walk with the caller's values may give it any definition?  Not for names the caller
    marked unknown (the axes of a residual: each key injects a value, which stays a name) or
    that only the driver knows (``GL_*``, ``__FILE__``, the profile names)."""
    if name.startswith("GL_") or name in _DRIVER_NAMES:
        return False
    return walk.table.lookup(DECLARED + name) is None


_DRIVER_NAMES = frozenset(MacroTable.TARGET_NAMES | {"__FILE__", "__LINE__"})


# -- expansion ------------------------------------------------------------------------------
class _Decline(Exception):
    """This invocation cannot be written out exactly: leave it to the driver."""


class _Rewriter:
    """C's macro expansion (hide sets, arguments expanded before substitution unless next to
    ``##``, rescans that read on into the code) over the tokens of one code span, with
    glslang's ``__LINE__``."""

    def __init__(self, walk):
        self.walk = walk
        self.declined = False     # an invocation that evaluates __LINE__ was left as written
        self.unsure = False       # read a macro an undecided group left unknown
        self.evaluated = False    # wrote a number somewhere

    # macros as the driver will see them; None: a name we leave for the driver to expand
    def lookup(self, name: str):
        table = self.walk.table
        m = table.lookup(name)
        if m is None:
            return None
        if m is UNKNOWN:
            if _undecided(self.walk, name):
                self.unsure = True
            return None
        if not isinstance(m, Macro):
            return None
        if m.origin == "define" and not self._injected_reaches(m):
            return None   # an injected value (an axis): its #define line is in the text
        return m

    def _injected_reaches(self, m: Macro) -> bool:
        if "__LINE__" in m.body or "##" in m.body:
            return True
        table = self.walk.table
        return any(isinstance(table.lookup(t), Macro) for t in m.body if _IDENT.match(t))

    # -- the span --------------------------------------------------------------------------
    def rewrite(self, lines: list[str], starts_in_comment: bool, numbers: list[int]) -> list[str]:
        text = "\n".join(lines)
        toks = _tokens(text, starts_in_comment)
        self.toks, self.numbers = toks, numbers
        edits = []
        prev = None          # the last token the driver will see before the next one
        self.budget = MAX_TOKENS   # for the span: a macro that doubles forty times is no hang
        i = 0
        while i < len(toks):
            tok, line, _, _ = toks[i]
            if tok == "__LINE__":
                edits.append((i, i, [str(numbers[line])]))
                self.evaluated = True
                prev = None
                i += 1
                continue
            m = self.lookup(tok) if tok[0].isalpha() or tok[0] == "_" else None
            if m is None:
                prev = tok
                i += 1
                continue
            self.pos, self.cur, self.line_seen = i + 1, numbers[line], False
            try:
                out = self._invoke(tok, m)
            except (_Decline, RecursionError) as err:   # RecursionError: arguments nested too deeply
                self.declined = True
                if self.budget < 0 or isinstance(err, RecursionError):
                    break   # the rest of the span stays as written
                prev = tok
                i += 1
                continue
            if out is None:          # a function-like name without arguments
                prev = tok
                i += 1
                continue
            j = self.pos - 1
            if self.line_seen:
                words = [t for t, _, _, _ in out]
                if self._exact(out, prev):
                    edits.append((i, j, words))
                    self.evaluated = True
                else:
                    self.declined = True
            if out:
                prev = out[-1][0]
            i = j + 1
        return _apply(text, toks, edits, len(lines))

    def _exact(self, out: list, prev) -> bool:
        """Will the driver, reading the written tokens, produce exactly them?"""
        for k, (tok, _, _, note) in enumerate(out):
            if tok in ("#", "##"):
                return False   # a '#' could start a directive
            if note is None:
                continue
            if k + 1 < len(out):
                after = out[k + 1][0]
            else:
                after = self.toks[self.pos][0] if self.pos < len(self.toks) else None
            if after == "(" or (note == "painted" and self.lookup(tok).params is None):
                return False   # a call the source did not make / a name it would expand again
        if out and out[0][0] == "(" and prev is not None and (prev[0].isalpha() or prev[0] == "_"):
            m = self.walk.table.lookup(prev)
            if m is not None:
                return False   # the name before might take the '(' as its call
        return True

    # -- C's algorithm -------------------------------------------------------------------------
    def _spend(self, n: int) -> None:
        self.budget -= n
        if self.budget < 0:
            raise _Decline()

    def _invoke(self, name: str, m: Macro):
        """The expansion of the invocation of ``m`` at the source token before ``self.pos``."""
        work: deque = deque()
        hide = frozenset((name,))
        if m.params is None:
            work.extend(self._substitute(m, [], hide))
        else:
            if self._peek(work, True) != "(":
                return None
            args = self._collect(work, True)
            self._check_arity(m, args)
            work.extend(self._substitute(m, args, hide))
        return self._rescan(work, True)

    def _peek(self, work: deque, source: bool):
        if work:
            return work[0][0]
        if source and self.pos < len(self.toks):
            tok, line, _, _ = self.toks[self.pos]
            self.cur = self.numbers[line]   # glslang's scanner has read it (and puts it back)
            return tok
        return None

    def _next(self, work: deque, source: bool):
        if work:
            return work.popleft()
        if source and self.pos < len(self.toks):
            tok, line, _, _ = self.toks[self.pos]
            self.pos += 1
            self.cur = self.numbers[line]
            return (tok, frozenset(), None)
        raise _Decline()   # the call goes on past this span (a directive): the driver's error

    def _collect(self, work: deque, source: bool) -> list[list]:
        self._next(work, source)  # "("
        args: list[list] = []
        cur: list = []
        depth = 0
        while True:
            item = self._next(work, source)
            self._spend(1)
            tok = item[0]
            if tok == "(":
                depth += 1
            elif tok == ")":
                if depth == 0:
                    args.append(cur)
                    return args
                depth -= 1
            elif tok == "," and depth == 0:
                args.append(cur)
                cur = []
                continue
            elif tok == "__LINE__":   # glslang: fixed at the line the scanner reads it on
                item = (tok, item[1], self.cur)
            cur.append(item)

    @staticmethod
    def _check_arity(m: Macro, args: list) -> None:
        if len(args) != len(m.params) and not (len(m.params) == 0 and args == [[]]):
            raise _Decline()

    def _substitute(self, m: Macro, args: list[list], hide: frozenset) -> list[tuple]:
        body = m.body
        if m.params is None and "##" not in body:
            self._spend(len(body))
            return [(t, hide, None) for t in body]
        index = {p: k for k, p in enumerate(m.params or ())}
        expanded: dict[int, list] = {}
        out: list[tuple] = []

        def raw(tok):
            if tok in index:
                return [(t, h | hide, v) for t, h, v in args[index[tok]]]
            return [(tok, hide, None)]

        k = 0
        while k < len(body):
            tok = body[k]
            if k + 2 < len(body) and body[k + 1] == "##":
                left = raw(tok)
                while k + 2 < len(body) and body[k + 1] == "##":
                    right = raw(body[k + 2])
                    if left and right:
                        left = left[:-1] + [(left[-1][0] + right[0][0], hide, None)] + right[1:]
                    else:
                        left = left or right
                    k += 2
                out += left
            elif tok in index:
                n = index[tok]
                if n not in expanded:
                    expanded[n] = self._rescan(deque(args[n]), False)
                out += [(t, h | hide, v) for t, h, v, _ in expanded[n]]
            else:
                out.append((tok, hide, None))
            k += 1
        self._spend(len(out))
        return out

    def _rescan(self, work: deque, source: bool) -> list[tuple]:
        """Expand ``work`` (reading on into the span for calls when ``source``): the tokens,
        each (text, hide set, line number or None, note: None, "painted" or "fn")."""
        out: list[tuple] = []
        while work:
            tok, hide, ival = work.popleft()
            self._spend(1)
            if tok == "__LINE__":
                self.line_seen = True
                out.append((str(ival if ival is not None else self.cur), hide, None, None))
                continue
            if not (tok[0].isalpha() or tok[0] == "_"):
                out.append((tok, hide, ival, None))
                continue
            if tok in hide:
                out.append((tok, hide, ival, "painted" if self.lookup(tok) is not None else None))
                continue
            m = self.lookup(tok)
            if m is None:
                out.append((tok, hide, ival, None))
            elif m.params is None:
                work.extendleft(reversed(self._substitute(m, [], hide | {tok})))
            elif self._peek(work, source) == "(":
                args = self._collect(work, source)
                self._check_arity(m, args)
                work.extendleft(reversed(self._substitute(m, args, hide | {tok})))
            else:
                out.append((tok, hide, ival, "fn"))
        return out


def _tokens(text: str, starts_in_comment: bool) -> list[tuple]:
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


def _apply(text: str, toks: list, edits: list, nlines: int) -> list[str]:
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

