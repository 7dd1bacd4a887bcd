"""Macros and ``#if`` expressions, evaluated the way glslang and the drivers do.

Three-valued: an expression is 1, 0, or unknown (``None``) when it depends on a macro
whose value the tool cannot know (``GL_ES`` without a target, extension macros, anything
the caller marks unknown).  Arithmetic is 32-bit signed with C truncating division, as in
glslang; ``&&`` and ``||`` short-circuit, and errors (undefined name in GLSL ES, division
by zero) are raised only in the part that is actually evaluated.
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass

from .errors import LimitExceededError, PreprocessError, Site

TOKEN = re.compile(r"""
    (?P<ws>[ \t\f\v]+)
  | (?P<num>0[xX][0-9A-Fa-f]+[uU]?|\d+[uU]?)
  | (?P<id>[A-Za-z_]\w*)
  | (?P<op>\#\#|<<|>>|<=|>=|==|!=|&&|\|\||[-+*/%<>!~&|^(),?:\#.])
  | (?P<other>\S)
""", re.X)

IDENT = re.compile(r"[A-Za-z_]\w*\Z")


class _Unknown:
    """Marker for a macro whose definition the tool cannot know."""

    def __repr__(self) -> str:
        return "UNKNOWN"


UNKNOWN = _Unknown()


@dataclass(frozen=True, slots=True)
class Macro:
    name: str
    body: tuple[str, ...]                 # replacement tokens
    params: tuple[str, ...] | None = None  # None: object-like
    site: Site | None = None              # where it was defined (None for -D / target)
    origin: str = "source"                # "source", "define" (-D), "target"

    def same_definition(self, other: "Macro") -> bool:
        return self.body == other.body and self.params == other.params


def tokenize(text: str) -> list[str]:
    return [m.group() for m in TOKEN.finditer(text) if m.lastgroup != "ws"]


def parse_define(rest: str, site: Site) -> Macro:
    m = re.match(r"\s*([A-Za-z_]\w*)", rest)
    if m is None:
        raise PreprocessError("#define needs a macro name", site)
    name = m.group(1)
    tail = rest[m.end():]
    params = None
    if tail.startswith("("):
        close = tail.find(")")
        if close < 0:
            raise PreprocessError(f"missing ')' in parameter list of macro {name}", site)
        raw = tail[1:close].strip()
        params = tuple(p.strip() for p in raw.split(",")) if raw else ()
        if any(not IDENT.match(p) for p in params):
            raise PreprocessError(f"bad parameter list of macro {name}", site)
        tail = tail[close + 1:]
    return Macro(name, tuple(tokenize(tail)), params, site)


def wrap32(v: int) -> int:
    v &= 0xFFFFFFFF
    return v - 0x100000000 if v & 0x80000000 else v


class MacroTable:
    """Name -> Macro or UNKNOWN; names absent are undefined.  Tracks names looked up."""

    TARGET_NAMES = frozenset({"GL_ES", "__VERSION__", "GL_core_profile", "GL_compatibility_profile"})

    def __init__(self, target_known: bool, log: list | None = None):
        self.defs: dict[str, object] = {}
        self.target_known = target_known
        self.tested: list[str] = []   # names conditionals looked up, in order (a log: see memo.py)
        self.log = log if log is not None else []   # every name looked up (the expansion memo)

    def lookup(self, name: str):
        self.log.append(name)
        return self.lookup_in(self.defs, name)

    def lookup_in(self, defs: dict, name: str):
        """What ``name`` means with the definitions ``defs`` (no logging)."""
        hit = defs.get(name)
        if hit is not None:
            return hit
        if name in self.TARGET_NAMES:
            return None if self.target_known else UNKNOWN
        if name.startswith("GL_") or name in ("__LINE__", "__FILE__"):
            return UNKNOWN
        return None


class Evaluator:
    """Evaluates one ``#if`` expression against a MacroTable."""

    def __init__(self, table: MacroTable, es: bool, site: Site):
        self.table = table
        self.es = es
        self.site = site

    # -- expansion ---------------------------------------------------------------------
    # C's algorithm, as glslang and glcpp follow it: a macro's replacement is rescanned together
    # with the tokens after it (so ``CHECK(330)`` works when CHECK names a function-like macro),
    # function-like arguments are macro-expanded before substitution unless next to ``##`` (or
    # after ``defined``, as glcpp does), and each token carries the names being expanded where
    # it came from (its hide set) so a macro never re-expands itself.  Iterative, with a token
    # budget: a macro that doubles forty times is an error, not a hang.
    MAX_TOKENS = 200_000

    def expand(self, tokens: list[str]) -> list[object]:
        """Resolve ``defined`` and expand macros; items are str tokens, ints, or UNKNOWN."""
        self.budget = self.MAX_TOKENS
        return self._rescan([(t, frozenset()) for t in tokens])

    def _spend(self, n: int) -> None:
        self.budget -= n
        if self.budget < 0:
            raise LimitExceededError(
                f"macro expansion in #if exceeds {self.MAX_TOKENS} tokens (a macro that doubles?)", self.site)

    def _defined(self, work: deque):
        paren = bool(work) and work[0][0] == "("
        if paren:
            work.popleft()
        if not work or not isinstance(work[0][0], str) or not IDENT.match(work[0][0]):
            raise PreprocessError("'defined' needs a macro name", self.site)
        name = work.popleft()[0]
        if paren:
            if not work or work[0][0] != ")":
                raise PreprocessError("missing ')' after 'defined(" + name, self.site)
            work.popleft()
        self.table.tested.append(name)
        hit = self.table.lookup(name)
        return UNKNOWN if hit is UNKNOWN else int(hit is not None)

    def _collect_args(self, work: deque, name: str) -> list[list[tuple]]:
        work.popleft()  # "("
        args, cur, depth = [], [], 0
        while work:
            item = work.popleft()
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
            cur.append(item)
        raise PreprocessError(f"unterminated argument list of macro {name}", self.site)

    def _substitute(self, macro: Macro, args: list[list[tuple]], hide: frozenset) -> list[tuple]:
        index = {p: k for k, p in enumerate(macro.params)}
        body = list(macro.body)
        raw = {k: [t for t, _ in a] for k, a in enumerate(args)}
        expanded: dict[int, list] = {}
        out: list[tuple] = []
        k = 0
        while k < len(body):
            tok = body[k]
            if k + 1 < len(body) and body[k + 1] == "##" and k + 2 < len(body):
                left = "".join(raw[index[tok]]) if tok in index else tok
                while k + 1 < len(body) and body[k + 1] == "##" and k + 2 < len(body):
                    right = body[k + 2]
                    left += "".join(raw[index[right]]) if right in index else right
                    k += 2
                out.append((left, hide))
                k += 1
                continue
            if tok in index:
                n = index[tok]
                if k > 0 and body[k - 1] == "defined" or (k > 1 and body[k - 1] == "(" and body[k - 2] == "defined"):
                    out += [(t, hide) for t in raw[n]]
                else:
                    if n not in expanded:
                        expanded[n] = self._rescan(list(args[n]))
                    out += [(t, hide) for t in expanded[n]]
            else:
                out.append((tok, hide))
            k += 1
        return out

    def _rescan(self, items: list[tuple]) -> list[object]:
        work = deque(items)
        out: list[object] = []
        while work:
            tok, hide = work.popleft()
            self._spend(1)
            if not isinstance(tok, str):
                out.append(tok)
            elif tok == "defined":
                out.append(self._defined(work))
            elif IDENT.match(tok) and tok not in hide:
                self.table.tested.append(tok)
                hit = self.table.lookup(tok)
                if hit is None:
                    out.append(tok)
                elif hit is UNKNOWN:
                    out.append(UNKNOWN)
                elif hit.params is None:
                    self._spend(len(hit.body))
                    work.extendleft(reversed([(b, hide | {tok}) for b in hit.body]))
                elif work and work[0][0] == "(":
                    args = self._collect_args(work, tok)
                    if len(args) != len(hit.params) and not (len(hit.params) == 0 and args == [[]]):
                        raise PreprocessError(
                            f"macro {tok} takes {len(hit.params)} argument(s), got {len(args)}", self.site)
                    replaced = self._substitute(hit, args, hide | {tok})
                    self._spend(len(replaced))
                    work.extendleft(reversed(replaced))
                else:
                    out.append(tok)  # a function-like macro name without arguments is not expanded
            else:
                out.append(tok)
        return out

    # -- evaluation --------------------------------------------------------------------
    def evaluate(self, text: str):
        tokens = tokenize(text)
        if not tokens:
            raise PreprocessError("#if with no expression", self.site)
        self.items = self.expand(tokens)
        self.pos = self.depth = 0
        try:
            value = self._binary(0, True)
        except RecursionError:
            raise LimitExceededError("#if expression nested too deeply", self.site) from None
        if self.pos != len(self.items):
            raise PreprocessError(f"unexpected '{self.items[self.pos]}' in #if expression", self.site)
        return value

    _PREC = {"||": 1, "&&": 2, "|": 3, "^": 4, "&": 5, "==": 6, "!=": 6,
             "<": 7, ">": 7, "<=": 7, ">=": 7, "<<": 8, ">>": 8,
             "+": 9, "-": 9, "*": 10, "/": 10, "%": 10}

    def _peek(self):
        return self.items[self.pos] if self.pos < len(self.items) else None

    def _binary(self, min_prec: int, live: bool):
        left = self._unary(live)
        while True:
            op = self._peek()
            prec = self._PREC.get(op) if isinstance(op, str) else None
            if prec is None or prec <= min_prec:
                return left
            self.pos += 1
            if op == "&&":
                right = self._binary(prec, live and left != 0)
                left = 0 if left == 0 or right == 0 else (None if None in (left, right) else 1)
            elif op == "||":
                right = self._binary(prec, live and (left is None or left == 0))
                left = 1 if (left not in (0, None)) or (right not in (0, None)) else (
                    None if None in (left, right) else 0)
            else:
                right = self._binary(prec, live)
                left = None if None in (left, right) else self._apply(op, left, right, live)

    def _apply(self, op: str, a: int, b: int, live: bool) -> int:
        if op in ("/", "%"):
            if b == 0:
                if live:
                    raise PreprocessError("division by zero in #if expression", self.site)
                return 0
            if a == -0x80000000 and b == -1:
                return 0  # INT_MIN / -1 and % -1: glslang answers 0 (C leaves it undefined)
            q = abs(a) // abs(b)
            q = q if (a >= 0) == (b >= 0) else -q
            return wrap32(q if op == "/" else a - q * b)
        if op in ("<<", ">>"):
            b &= 31  # glslang shifts 32-bit ints on the host, which uses the count modulo 32
            return wrap32(a << b) if op == "<<" else wrap32(a >> b)
        return {
            "+": lambda: wrap32(a + b), "-": lambda: wrap32(a - b), "*": lambda: wrap32(a * b),
            "<": lambda: int(a < b), ">": lambda: int(a > b), "<=": lambda: int(a <= b),
            ">=": lambda: int(a >= b), "==": lambda: int(a == b), "!=": lambda: int(a != b),
            "&": lambda: a & b, "^": lambda: a ^ b, "|": lambda: a | b,
        }[op]()

    MAX_NESTING = 128   # parentheses; each level costs the parser a few Python frames

    def _unary(self, live: bool):
        prefix = []   # iterative: 5,000 unary minus signs are an expression, not a RecursionError
        while (tok := self._peek()) in ("+", "-", "~", "!"):
            prefix.append(tok)
            self.pos += 1
        v = self._primary(live)
        for op in reversed(prefix):
            if v is None:
                return None
            v = {"+": v, "-": wrap32(-v), "~": wrap32(~v), "!": int(v == 0)}[op]
        return v

    def _primary(self, live: bool):
        tok = self._peek()
        if tok is None:
            raise PreprocessError("#if expression ends too early", self.site)
        self.pos += 1
        if tok is UNKNOWN:
            return None
        if isinstance(tok, int):
            return tok
        if tok == "(":
            self.depth += 1
            if self.depth > self.MAX_NESTING:
                raise LimitExceededError(f"#if expression nested deeper than {self.MAX_NESTING} parentheses",
                                         self.site)
            v = self._binary(0, live)
            if self._peek() != ")":
                raise PreprocessError("missing ')' in #if expression", self.site)
            self.pos += 1
            self.depth -= 1
            return v
        if tok[0].isdigit():
            return self._number(tok)
        if IDENT.match(tok):
            if live and self.es:
                raise PreprocessError(
                    f"'{tok}' is not defined: GLSL ES rejects undefined macros in #if "
                    f"(define it, e.g. -D {tok}=0)", self.site)
            return 0
        raise PreprocessError(f"unexpected '{tok}' in #if expression", self.site)

    def _number(self, tok: str) -> int:
        if tok[-1] in "uU":
            raise PreprocessError(f"unsigned literal '{tok}' is not allowed in #if", self.site)
        try:
            if tok[:2] in ("0x", "0X"):
                v = int(tok, 16)
            elif len(tok) > 1 and tok[0] == "0":
                v = int(tok, 8)
            else:
                v = int(tok)
        except ValueError:
            raise PreprocessError(f"bad number '{tok}' in #if", self.site) from None
        return wrap32(v)
