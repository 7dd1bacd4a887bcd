"""Conditional groups of the walk: decide, drop, or keep them when the outcome is unknown.

A group whose condition is known keeps one branch and loses its directives; a group that
depends on something unknown keeps every directive and branch, and the macro and include-once
state is restored between its branches (what a branch changes becomes unknown after it).
"""

from __future__ import annotations

import re

from .errors import PreprocessError, Site
from .expr import UNKNOWN, Evaluator, Macro, tokenize
from .source import FileScan

_DEFINE_NAME = re.compile(r"[A-Za-z_]\w*\Z")
_DECIMAL = re.compile(r"(0|[1-9]\d{0,8})\Z")  # fits int32 without wrapping
_COMPARE = {"==": int.__eq__, "!=": int.__ne__, "<": int.__lt__, ">": int.__gt__,
            "<=": int.__le__, ">=": int.__ge__}


class _Frame:
    """One #if group of the file being walked."""

    __slots__ = ("parent_active", "taking", "done", "seen_else", "site", "kept",
                 "snapshot", "touched")

    def __init__(self, parent_active: bool, site: Site):
        self.parent_active = parent_active
        self.taking = False
        self.done = False       # a branch was definitely taken: the rest are dead
        self.seen_else = False
        self.site = site
        self.kept = False       # directives are emitted (condition unknown)
        self.snapshot = None
        self.touched: set[str] = set()


class ConditionalsMixin:
    """The ``_Walk`` methods for #if/#ifdef/#ifndef/#elif/#else/#endif."""

    def _evaluate(self, scan: FileScan, d, site: Site):
        """1, 0, or None (unknown) for an #if/#elif/#ifdef/#ifndef directive."""
        parsed = scan.memo.get(d.line)
        if parsed is None:
            parsed = scan.memo[d.line] = self._parse_condition(d, site)
        kind, arg = parsed
        table = self.table
        if kind == "name":  # #ifdef / #ifndef
            table.tested.append(arg)
            hit = table.lookup(arg)
            if hit is UNKNOWN:
                return None
            return int((hit is not None) == (d.name == "ifdef"))
        if kind == "compare":  # NAME op NUMBER, the commonest #if: no evaluator needed
            name, op, number = arg
            hit = table.lookup(name)
            body = hit.body if isinstance(hit, Macro) and hit.params is None else ()
            if len(body) == 1 and _DECIMAL.match(body[0]):
                table.tested.append(name)
                return int(_COMPARE[op](int(body[0]), number))
        return Evaluator(table, bool(self.es), site).evaluate(d.rest)

    @staticmethod
    def _parse_condition(d, site: Site):
        toks = tokenize(d.rest)
        if d.name in ("ifdef", "ifndef"):
            if len(toks) != 1 or not _DEFINE_NAME.match(toks[0]):
                raise PreprocessError(f"#{d.name} needs exactly one macro name", site)
            return ("name", toks[0])
        if len(toks) == 3 and _DEFINE_NAME.match(toks[0]) and toks[1] in _COMPARE \
                and _DECIMAL.match(toks[2]):
            return ("compare", (toks[0], toks[1], int(toks[2])))
        return ("expr", None)

    def _open_kept(self, frame: _Frame) -> None:
        frame.kept = True
        frame.snapshot = (dict(self.table.defs), set(self.once))
        self.unknown_depth += 1

    def _branch_end(self, frame: _Frame) -> None:
        """Leaving one branch of a kept group: remember what it changed, restore the state."""
        defs, once = frame.snapshot
        cur = self.table.defs
        frame.touched |= {k for k in cur.keys() | defs.keys() if cur.get(k) is not defs.get(k)}
        self.maybe_once |= self.once - once
        self.table.defs = dict(defs)
        self.once = set(once)

    def _conditional(self, scan: FileScan, instance: int, frames: list, d, active: bool) -> None:
        site = scan.site(d.line)
        name = d.name
        if name in ("if", "ifdef", "ifndef"):
            frame = _Frame(active, site)
            frames.append(frame)
            if not active:
                frame.done = True
                return
            value = self._evaluate(scan, d, site)
            if value is None:
                self._open_kept(frame)
                self._keep(scan, instance, d)
                frame.taking = True
            else:
                frame.taking = frame.done = bool(value)
            return
        if not frames:
            raise PreprocessError(f"#{name} without #if", site)
        if name in ("else", "endif") and d.rest.strip():  # rejected by Mesa and glslang, dead or not
            raise PreprocessError(f"unexpected tokens after #{name}: {d.rest.strip()!r}", site)
        frame = frames[-1]
        if name == "endif":
            frames.pop()
            if frame.kept:
                self._branch_end(frame)
                for touched in frame.touched:
                    self.table.defs[touched] = UNKNOWN
                self.unknown_depth -= 1
                self._keep(scan, instance, d)
            return
        if frame.seen_else:
            raise PreprocessError(f"#{name} after #else (the group starts at {frame.site})", site)
        if name == "else":
            frame.seen_else = True
        if not frame.parent_active:
            return
        if frame.done:
            if frame.taking and frame.kept:
                self._branch_end(frame)
            frame.taking = False
            return
        if frame.kept:
            self._branch_end(frame)
        value = 1 if name == "else" else self._evaluate(scan, d, site)
        if value is None:
            if frame.kept:
                self._keep(scan, instance, d)  # #elif stays #elif
            else:
                self._open_kept(frame)
                expr = d.rest.strip()
                self._emit_rewritten(f"#if {expr}", scan, instance, d)
            frame.taking = True
        elif value:
            if frame.kept:
                self._emit_rewritten("#else", scan, instance, d) if name == "elif" else self._keep(
                    scan, instance, d)
            frame.taking = frame.done = True
        else:
            frame.taking = False
