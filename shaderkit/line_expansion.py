"""C's macro expansion over one code span's tokens, with glslang's ``__LINE__`` numbers
(line_macros.py says which numbers): the invocations whose expansion reads ``__LINE__``, written
out where the driver will read back exactly the same tokens, declined where it would not."""

from __future__ import annotations

import re
from collections import deque

from .expr import UNKNOWN, Macro
from .line_marks import undecided
from .line_tokens import span_tokens, write_edits

_IDENT = re.compile(r"[A-Za-z_]\w*\Z")
MAX_TOKENS = 50_000   # per code span: rewriting stops there, the rest is left to the driver


class _Decline(Exception):
    """This invocation cannot be written out exactly: leave it to the driver."""


class SpanRewriter:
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
            if undecided(self.walk, name):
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
        toks = span_tokens(text, starts_in_comment)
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
        return write_edits(text, toks, edits, len(lines))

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
