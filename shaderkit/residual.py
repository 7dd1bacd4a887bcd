"""Residual stage texts: a stage preprocessed once with its axes unknown, then evaluated per key.

::

    stage file --preprocess: axes unknown, one #define line per axis--> residual Unit
    residual text --split at its conditional directives--> pieces and groups (a tree)
    key --walk the tree, memoised per chunk on the macro names it reads--> selected pieces
        --> the canonical text of the variant: the selected pieces' canonical texts

The residual is what a matrix bundle ships and a client compiles: the driver evaluates the
kept conditionals with the define block's values.  Only that block (one line per axis, in
sorted order) differs between variants, so one origin map is exact for every variant.

Identity (``Residual.canonical_hash``) equals ``Unit.canonical_text`` of the text the walk
selects: canonical text is line based (tokens joined by one space, runs of line breaks folded
to one), so the canonical text of ``A + "\\n" + B`` is that of ``A`` and that of ``B`` joined
by one line break, empty ones dropped -- provided no comment and no ``\\`` continuation crosses
the boundary (checked: such a residual raises ``Undecidable`` and its callers resolve its keys
one by one).  Define lines of axes the selected code does not use are dropped, as
``Unit.canonical_text`` drops unused injected defines, and so is the tool's own include-once
guard (``#define SHADERKIT_ONCE_...``, written only where an include sits under an undecided
branch): the selected text is then the text that preprocessing with the key's values writes.
"""

from __future__ import annotations

import hashlib
import re

from .errors import PreprocessError, Site
from .expr import UNKNOWN, Evaluator, Macro, MacroTable, parse_define, tokenize
from .source import CodeSpan, scan_text
from .unit import Unit

_COMMENTS = re.compile(r"//[^\n]*|/\*.*?\*/", re.DOTALL)
_CANON_TOKEN = re.compile(r"[A-Za-z_]\w*|\d[\w.]*|\.\d[\w.]*|\n|\S")   # as unit.py
_LINE_BREAKS = re.compile(r"\s*\n\s*")
_IDENT = re.compile(r"[A-Za-z_]\w*")
_CONDITIONALS = frozenset({"if", "ifdef", "ifndef", "elif", "else", "endif"})
ONCE_GUARD = "pragma once guard"       # the origin map's label of the include-once wrapper
CHUNK_VALUES = 256                     # a chunk of top-level nodes reads at most this many keys


class Undecidable(Exception):
    """The residual cannot be evaluated per key by itself (a condition on an unknown macro,
    a comment across a conditional): resolve its keys one by one."""


def canonical_piece(text: str) -> str:
    """``Unit.canonical_text`` of ``text`` without its final line break ("" when it has no token)."""
    body = _COMMENTS.sub(" ", text.replace("\\\n", ""))
    return _LINE_BREAKS.sub("\n", " ".join(_CANON_TOKEN.findall(body))).strip("\n ")


class _Seg:
    __slots__ = ("ops", "piece")

    def __init__(self, piece: int, ops: tuple):
        self.piece, self.ops = piece, ops      # ops: ((name, Macro | None, site), ...)


class _Group:
    __slots__ = ("branches", "reads")

    def __init__(self):
        self.branches: list = []               # [(directive, site, nodes)]
        self.reads: tuple = ()


class _Chunk:
    __slots__ = ("memo", "nodes", "reads")

    def __init__(self, nodes, reads):
        self.nodes, self.reads, self.memo = nodes, reads, {}


class Residual:
    """One stage file at one target with ``axes`` unknown: its Unit and a per-key evaluator."""

    def __init__(self, unit: Unit, axes: tuple[str, ...], sizes: dict | None = None):
        self.unit = unit
        self.axes = tuple(axes)                       # the define block, in order
        self.sizes = sizes or {}                      # axis -> how many values it has
        self.define_lines = {a: unit.define_lines[a] for a in self.axes}
        # one piece per segment of the tree (not shared when equal): a code-only edit then
        # changes piece texts but no piece number, and ``adopt`` can keep every key's text
        self.pieces: list[str] = []                   # canonical piece texts ("" dropped later)
        self.piece_axes: list[frozenset] = []         # axes each piece uses in code
        self.piece_errors: list[tuple] = []           # residual lines (1-based) of its #error lines
        self.shape: tuple = ()                        # the tree without its code: see ``adopt``
        self.bodies: dict[tuple, int] = {}            # selected pieces -> body id
        self.body_axes: list[tuple] = []              # body id -> axes its code uses
        self.texts: dict[tuple, int] = {}             # (body id, used axis values) -> text id
        self.text_keys: list[tuple] = []
        self._hashes: dict[int, str] = {}
        self._by_values: dict[tuple, int] = {}        # seen axes' values -> text id
        self.failed: Undecidable | None = None        # set when a key met an undecidable #if
        self._target_env: dict | None = None
        self._axis_macros: dict = {}                  # (axis, value) -> its Macro
        self._parse()

    # -- building ------------------------------------------------------------------------
    def _piece(self, text: str, axes: frozenset = frozenset(), errors: tuple = ()) -> int:
        self.pieces.append(canonical_piece(text))
        self.piece_axes.append(axes)
        self.piece_errors.append(errors)
        return len(self.pieces) - 1

    def _parse(self) -> None:
        unit = self.unit
        if unit.line_positions or unit.line_unknown:
            # its __LINE__ numbers (or the driver's) need not be what a key's own walk writes
            raise Undecidable(f"{unit.path}: __LINE__ reached through a macro that depends on "
                              "the key, or left to the driver")
        scan = scan_text(unit.text, unit.path)
        lines = scan.lines
        axis_at = {line - 1: a for a, line in self.define_lines.items()}
        omap = unit.origin_map
        axes = frozenset(self.axes)
        top: list = []
        stack: list[tuple[_Group, list]] = []
        nodes = top
        seg_lines: list[str] = []
        seg_ops: list = []
        seg_errors: list[int] = []
        defined_at: dict[str, list] = {}              # name -> bodies of its #define/#undef sites
        conditions: list[tuple[_Group, set]] = []
        prev_in_comment = False

        def close():
            if seg_lines or seg_ops:
                text = "\n".join(seg_lines)
                code = _COMMENTS.sub(" ", text)
                # as Unit.used_identifiers: a pasted name can be any axis
                used = axes if "##" in code else frozenset(_IDENT.findall(code)) & axes
                nodes.append(_Seg(self._piece(text, used, tuple(seg_errors)), tuple(seg_ops)))
            seg_lines.clear()
            seg_ops.clear()
            seg_errors.clear()

        for it in scan.items:
            if isinstance(it, CodeSpan):
                seg_lines.extend(lines[it.start:it.end])
                prev_in_comment = it.ends_in_comment
                continue
            site = self._site(it.line)
            if it.name in _CONDITIONALS:
                if prev_in_comment or it.starts_in_comment or it.ends_in_comment or (
                        seg_lines and seg_lines[-1].endswith("\\")):
                    raise Undecidable(f"{site}: a comment or continuation crosses #{it.name}")
                close()
                if it.name in ("if", "ifdef", "ifndef"):
                    group = _Group()
                    nodes.append(group)
                    stack.append((group, nodes))
                    conditions.append((group, set()))
                elif not stack:
                    raise PreprocessError(f"#{it.name} without #if", site)
                group, parent = stack[-1]
                if it.name == "endif":
                    stack.pop()
                    nodes = parent
                else:
                    nodes = []
                    group.branches.append((it, site, nodes))
                    names = set(tokenize(it.rest)) if it.name != "else" else set()
                    for g, reads in conditions:
                        if any(g is s for s, _ in stack):
                            reads |= names
                prev_in_comment = False
                continue
            prev_in_comment = it.ends_in_comment
            if it.line in axis_at:                   # the define block: one piece per axis
                close()
                nodes.append(_Seg(-1 - self.axes.index(axis_at[it.line]), ()))
                continue
            if it.name == "error":
                seg_errors.append(it.line + 1)
            if it.name in ("define", "undef"):
                if it.name == "define":
                    macro = parse_define(it.rest, site)
                    name, body = macro.name, macro.body
                else:
                    name, macro, body = it.rest.strip(), None, ()
                defined_at.setdefault(name, []).append(body)
                origin = omap.origin(it.line + 1)
                if origin is not None and origin.injected == ONCE_GUARD:
                    close()                          # the tool's own line: no canonical text
                    nodes.append(_Seg(self._piece(""), ((name, macro, site),)))
                    continue
                seg_ops.append((name, macro, site))
            seg_lines.extend(lines[it.line:it.line + it.nlines])
        close()
        if stack:
            raise PreprocessError("#if without #endif", stack[-1][0].branches[0][1])
        # what a group reads: its conditions' names, closed over the bodies defining them
        for group, names in conditions:
            todo = list(names)
            while todo:
                for body in defined_at.get(todo.pop(), ()):
                    for tok in body:
                        if _IDENT.match(tok) and tok not in names:
                            names.add(tok)
                            todo.append(tok)
            group.reads = tuple(sorted(n for n in names if _IDENT.match(n)))
        tracked = {n for _, names in conditions for n in names} | axes | {
            n for n, sites in defined_at.items() if len(sites) > 1}
        self._prune(top, tracked)
        self.shape = self._shape(top)
        read = {n for g, _ in conditions for n in g.reads}
        self.seen = tuple(a for a in self.axes if a in read or any(a in u for u in self.piece_axes))
        self.chunks = self._chunks(top)

    def _prune(self, nodes: list, tracked: set) -> None:
        """Keep the ops of names that can matter: read by a condition, or defined twice."""
        for k, node in enumerate(nodes):
            if isinstance(node, _Seg):
                if node.ops:
                    nodes[k] = _Seg(node.piece, tuple(op for op in node.ops if op[0] in tracked))
            else:
                names = set(node.reads)
                for _, _, sub in node.branches:
                    self._prune(sub, tracked)
                    names |= _op_names(sub)
                node.reads = tuple(sorted(names))

    def _shape(self, nodes: list) -> tuple:
        """What a walk depends on: the tree, its conditions, the ops of the names that can
        matter and the axes each piece uses -- not the pieces' code (see ``adopt``)."""
        out = []
        for node in nodes:
            if isinstance(node, _Seg):
                out.append((self.piece_axes[node.piece] if node.piece >= 0 else node.piece,
                            tuple((n, m and (m.params, m.body)) for n, m, _ in node.ops)))
            else:
                out.append(tuple((d.name, d.rest, self._shape(sub)) for d, _, sub in node.branches))
        return tuple(out)

    def _chunks(self, top: list) -> list:
        """Top-level nodes in runs whose reads span at most CHUNK_VALUES assignments."""
        chunks, current, reads = [], [], set()
        for node in top:
            names = set(node.reads) if isinstance(node, _Group) else {op[0] for op in node.ops}
            merged = reads | names
            if current and self._span(merged) > CHUNK_VALUES:
                chunks.append(_Chunk(current, tuple(sorted(reads))))
                current, merged = [], names
            current.append(node)
            reads = merged
        if current:
            chunks.append(_Chunk(current, tuple(sorted(reads))))
        return chunks

    def _span(self, names) -> int:
        """How many assignments of ``names`` a chunk may meet: an axis its values, others 2."""
        n = 1
        for name in names:
            n *= self.sizes.get(name, 2)
        return n

    def _site(self, line0: int) -> Site:
        origin = self.unit.origin_map.origin(line0 + 1)
        if origin is None or origin.path is None:
            return Site(self.unit.path, line0 + 1)
        return Site(origin.path, origin.line)

    # -- evaluation ----------------------------------------------------------------------
    def base_env(self, values: dict) -> dict:
        """The macros before the first line: the target's and the key's axes."""
        if self._target_env is None:
            self._target_env = self._target_macros()
        env = dict(self._target_env)
        macros = self._axis_macros
        for a in self.axes:
            m = macros.get((a, values[a]))
            if m is None:
                m = macros[(a, values[a])] = Macro(a, tuple(tokenize(str(values[a]))), origin="define")
            env[a] = m
        return env

    def _target_macros(self) -> dict:
        env: dict = {}
        unit = self.unit
        if unit.version is not None:
            env["__VERSION__"] = Macro("__VERSION__", (str(unit.version),), origin="target")
            if unit.es:
                env["GL_ES"] = Macro("GL_ES", ("1",), origin="target")
            elif unit.version >= 150:
                first = unit.text.split("\n", 1)[0]
                name = "GL_compatibility_profile" if "compatibility" in first else "GL_core_profile"
                env[name] = Macro(name, ("1",), origin="target")
        return env

    def text_id(self, values: dict) -> int:
        """The variant text of ``values`` (axis -> value; every axis in ``self.axes``)."""
        key = tuple(values[a] for a in self.seen)
        hit = self._by_values.get(key)
        if hit is None:
            try:
                hit = self._by_values[key] = self._evaluate(values)
            except Undecidable as err:
                self.failed = err
                raise
        return hit

    def _evaluate(self, values: dict) -> int:
        env = self.base_env(values)
        pieces: list[int] = []
        for chunk in self.chunks:
            # macros are shared objects (one per axis value, one per #define site), so their
            # identities tell states apart: equal ids, equal definitions (unequal: a miss only)
            sig = tuple(map(id, map(env.get, chunk.reads)))
            hit = chunk.memo.get(sig)
            if hit is None:
                out, ops = [], []
                try:
                    self._run(chunk.nodes, env, out, ops)
                    hit = chunk.memo[sig] = (tuple(out), tuple(ops), None)
                except PreprocessError as err:
                    chunk.memo[sig] = ((), (), err)
                    raise
            else:
                if hit[2] is not None:
                    raise hit[2]
                for name, macro, _ in hit[1]:
                    _set(env, name, macro)
            pieces.extend(hit[0])
        body = tuple(pieces)
        bid = self.bodies.get(body)
        if bid is None:
            bid = self.bodies[body] = len(self.body_axes)
            used = frozenset().union(*(self.piece_axes[p] for p in body if p >= 0))
            self.body_axes.append(tuple(a for a in self.axes if a in used))
        tkey = (bid, tuple(values[a] for a in self.body_axes[bid]))
        tid = self.texts.get(tkey)
        if tid is None:
            tid = self.texts[tkey] = len(self.text_keys)
            self.text_keys.append((body, dict(zip(self.body_axes[bid], tkey[1]))))
        return tid

    def _run(self, nodes, env: dict, out: list, ops: list) -> None:
        for node in nodes:
            if isinstance(node, _Seg):
                out.append(node.piece)
                for name, macro, site in node.ops:
                    old = env.get(name)
                    if macro is not None and isinstance(old, Macro) and not old.same_definition(macro):
                        raise PreprocessError(f"macro {name} redefined with a different value", site)
                    _set(env, name, macro)
                    ops.append((name, macro, site))
                continue
            for d, site, sub in node.branches:
                if d.name == "else" or self._condition(d, site, env):
                    self._run(sub, env, out, ops)
                    break

    def _condition(self, d, site: Site, env: dict) -> bool:
        table = MacroTable(target_known=self.unit.version is not None)
        table.defs = env
        if d.name in ("ifdef", "ifndef"):
            hit = table.lookup(d.rest.strip())
            value = None if hit is UNKNOWN else int((hit is not None) == (d.name == "ifdef"))
        else:
            value = Evaluator(table, bool(self.unit.es), site).evaluate(d.rest)
        if value is None:
            raise Undecidable(f"{site}: #{d.name}{d.rest} depends on a macro no key sets")
        return bool(value)

    def adopt(self, old: "Residual") -> bool:
        """Take over ``old``'s per-key texts when this residual is ``old`` after an edit that
        leaves every walk alike (the same tree and conditions, the same ops of the names that
        can matter, the same axes per piece: only piece texts differ, e.g. code, or a #define
        nothing tests), so no key is walked again; hashes stay for texts whose pieces are all
        unchanged."""
        if (old.shape != self.shape or old.axes != self.axes or old.seen != self.seen
                or old.sizes != self.sizes or old.failed is not None
                or old._target_macros() != self._target_macros()):
            return False
        changed = {k for k, (a, b) in enumerate(zip(old.pieces, self.pieces)) if a != b}
        self.bodies, self.body_axes = old.bodies, old.body_axes
        self.texts, self.text_keys, self._by_values = old.texts, old.text_keys, old._by_values
        self._hashes = {t: h for t, h in old._hashes.items()
                        if changed.isdisjoint(old.text_keys[t][0])}
        return True

    def error_lines(self, tid: int) -> list[int]:
        """Residual lines (1-based) of the ``#error`` directives text ``tid`` keeps."""
        errors = self.piece_errors
        return [n for p in self.text_keys[tid][0] if p >= 0 for n in errors[p]]

    # -- results -------------------------------------------------------------------------
    def canonical_text(self, tid: int) -> str:
        body, used = self.text_keys[tid]
        parts = []
        for p in body:
            if p < 0:
                axis = self.axes[-1 - p]
                if axis in used:
                    parts.append(canonical_piece(f"#define {axis} {used[axis]}"))
            elif self.pieces[p]:
                parts.append(self.pieces[p])
        return "\n".join(parts) + "\n"

    def canonical_hash(self, tid: int) -> str:
        h = self._hashes.get(tid)
        if h is None:
            h = self._hashes[tid] = hashlib.sha256(self.canonical_text(tid).encode()).hexdigest()
        return h


def _set(env: dict, name: str, macro) -> None:
    if macro is None:
        env.pop(name, None)
    else:
        env[name] = macro


def _op_names(nodes) -> set:
    out = set()
    for node in nodes:
        if isinstance(node, _Seg):
            out |= {op[0] for op in node.ops}
        else:
            out |= set(node.reads)
    return out
