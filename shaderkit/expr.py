"""Macros and ``#if`` expressions, evaluated the way glslang and the drivers do.

Three-valued: an expression is 1, 0, or unknown (``None``) when it depends on a macro
whose value the tool cannot know (``GL_ES`` without a target, extension macros, anything
the caller marks unknown).  Arithmetic is 32-bit signed with C truncating division, as in
glslang; ``&&`` and ``||`` short-circuit, and errors (undefined name in GLSL ES, division
by zero) are raised only in the part that is actually evaluated.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .errors import PreprocessError, Site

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
    def expand(self, tokens: list[str]) -> list[object]:
        """Resolve ``defined`` and expand macros; items are str tokens, ints, or UNKNOWN."""
        return self._rescan(tokens, frozenset())

    def _defined(self, tokens: list[str], i: int):
        j = i + 1
        paren = j < len(tokens) and tokens[j] == "("
        if paren:
            j += 1
        if j >= len(tokens) or not IDENT.match(tokens[j]):
            raise PreprocessError("'defined' needs a macro name", self.site)
        name = tokens[j]
        j += 1
        if paren:
            if j >= len(tokens) or tokens[j] != ")":
                raise PreprocessError("missing ')' after 'defined(" + name, self.site)
            j += 1
        self.table.tested.append(name)
        hit = self.table.lookup(name)
        return j, (UNKNOWN if hit is UNKNOWN else int(hit is not None))

    def _expand_token(self, tokens: list[str], i: int, hide: frozenset) -> tuple[list, int]:
        """Expand tokens[i] (an identifier): (replacement, index after what it consumed)."""
        name = tokens[i]
        if name in hide:
            return [name], i + 1
        self.table.tested.append(name)
        hit = self.table.lookup(name)
        if hit is None:
            return [name], i + 1
        if hit is UNKNOWN:
            return [UNKNOWN], i + 1
        if hit.params is None:
            return self._rescan(list(hit.body), hide | {name}), i + 1
        j = i + 1
        if j >= len(tokens) or tokens[j] != "(":
            return [name], j  # a function-like macro name without arguments is not expanded
        args, j = self._collect_args(tokens, j + 1, name)
        if len(args) != len(hit.params) and not (len(hit.params) == 0 and args == [[]]):
            raise PreprocessError(
                f"macro {name} takes {len(hit.params)} argument(s), got {len(args)}", self.site)
        return self._rescan(self._substitute(hit, args), hide | {name}), j

    def _collect_args(self, tokens, j, name):
        args, cur, depth = [], [], 0
        while j < len(tokens):
            tok = tokens[j]
            if tok == "(":
                depth += 1
            elif tok == ")":
                if depth == 0:
                    args.append(cur)
                    return args, j + 1
                depth -= 1
            elif tok == "," and depth == 0:
                args.append(cur)
                cur = []
                j += 1
                continue
            cur.append(tok)
            j += 1
        raise PreprocessError(f"unterminated argument list of macro {name}", self.site)

    def _substitute(self, macro: Macro, args) -> list[str]:
        index = {p: k for k, p in enumerate(macro.params)}
        body = list(macro.body)
        out: list[str] = []
        k = 0
        while k < len(body):
            tok = body[k]
            if k + 1 < len(body) and body[k + 1] == "##" and k + 2 < len(body):
                left = "".join(args[index[tok]]) if tok in index else tok
                right = body[k + 2]
                right = "".join(args[index[right]]) if right in index else right
                out.append(left + right)
                k += 3
                continue
            if tok in index:
                out.extend(args[index[tok]])  # substituted raw, expanded by the rescan
            else:
                out.append(tok)
            k += 1
        return out

    def _rescan(self, tokens: list[str], hide: frozenset) -> list[object]:
        out: list[object] = []
        i = 0
        while i < len(tokens):
            tok = tokens[i]
            if tok == "defined":
                i, value = self._defined(tokens, i)
                out.append(value)
            elif IDENT.match(tok):
                replacement, i = self._expand_token(tokens, i, hide)
                out.extend(replacement)
            else:
                out.append(tok)
                i += 1
        return out

    # -- evaluation --------------------------------------------------------------------
    def evaluate(self, text: str):
        tokens = tokenize(text)
        if not tokens:
            raise PreprocessError("#if with no expression", self.site)
        self.items = self.expand(tokens)
        self.pos = 0
        value = self._binary(0, True)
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
            q = abs(a) // abs(b)
            q = q if (a >= 0) == (b >= 0) else -q
            return wrap32(q if op == "/" else a - q * b)
        if op in ("<<", ">>"):
            if b < 0 or b > 31:
                return 0  # undefined in C; glslang gives implementation results: treat as 0
            return wrap32(a << b) if op == "<<" else wrap32(a >> b)
        return {
            "+": lambda: wrap32(a + b), "-": lambda: wrap32(a - b), "*": lambda: wrap32(a * b),
            "<": lambda: int(a < b), ">": lambda: int(a > b), "<=": lambda: int(a <= b),
            ">=": lambda: int(a >= b), "==": lambda: int(a == b), "!=": lambda: int(a != b),
            "&": lambda: a & b, "^": lambda: a ^ b, "|": lambda: a | b,
        }[op]()

    def _unary(self, live: bool):
        tok = self._peek()
        if tok is None:
            raise PreprocessError("#if expression ends too early", self.site)
        self.pos += 1
        if tok is UNKNOWN:
            return None
        if isinstance(tok, int):
            return tok
        if tok in ("+", "-", "~", "!"):
            v = self._unary(live)
            if v is None:
                return None
            return {"+": v, "-": wrap32(-v), "~": wrap32(~v), "!": int(v == 0)}[tok]
        if tok == "(":
            v = self._binary(0, live)
            if self._peek() != ")":
                raise PreprocessError("missing ')' in #if expression", self.site)
            self.pos += 1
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
