"""The preprocessor: includes, include-once, conditionals, define injection -> ``Unit``.

::

    file --scan (cached)--> items --walk--> output lines + OriginMap --> Unit
                              |              ^
              #include -------+--resolve-----+  (once, cycles, roots, limits)
              #if/#elif ------+--evaluate: 1 -> keep branch, drop directives
                                           0 -> drop branch (includes not resolved)
                                           unknown -> keep the directives and every branch

Removed lines are dropped, not blanked: the origin map records where every output line
came from, so nothing needs to stay at its old position.
"""

from __future__ import annotations

import gc
import hashlib
import itertools
import os
import re
from dataclasses import dataclass

from .errors import (IncludeCycleError, IncludeEscapeError, IncludeNotFoundError,
                     LimitExceededError, PreprocessError, Site, UsageError)
from .expr import UNKNOWN, Evaluator, Macro, MacroTable, parse_define, tokenize
from . import memo
from .origin import OriginMap
from .paths import display_path
from .source import CodeSpan, FileScan, SourceCache
from .unit import LineDirective, Unit

_CONDITIONALS = frozenset({"if", "ifdef", "ifndef", "elif", "else", "endif"})
_TARGET = re.compile(r"(gl|es)(\d{3})\Z")
_DEFINE_NAME = re.compile(r"[A-Za-z_]\w*\Z")
_INCLUDE_EXTENSIONS = ("GL_GOOGLE_include_directive", "GL_GOOGLE_cpp_style_line_directive")
_VERSION = re.compile(r"\s*(\d+)\s*(\w+)?\s*\Z")
_DECIMAL = re.compile(r"(0|[1-9]\d{0,8})\Z")  # fits int32 without wrapping
_COMPARE = {"==": int.__eq__, "!=": int.__ne__, "<": int.__lt__, ">": int.__gt__,
            "<=": int.__le__, ">=": int.__ge__}


@dataclass(frozen=True)
class Limits:
    max_include_depth: int = 64
    max_output_bytes: int = 16 * 1024 * 1024
    max_file_bytes: int = 4 * 1024 * 1024
    max_includes: int = 20_000   # expansions per unit: real shaders use hundreds; bombs millions


def parse_target(target: str | None) -> tuple[int, bool] | None:
    """'gl330' -> (330, False), 'es300' -> (300, True)."""
    if target is None:
        return None
    m = _TARGET.match(target)
    if m is None:
        raise UsageError(f"unknown target {target!r} (use gl330, es300, gl150, ...)")
    return int(m.group(2)), m.group(1) == "es"


def version_line(version: int, es: bool) -> str:
    return f"#version {version}{' es' if es else ''}"


def check_define_name(name: str) -> None:
    if not _DEFINE_NAME.match(name):
        raise UsageError(f"-D {name!r}: not a valid macro name")
    if name.startswith("GL_") or "__" in name:
        raise UsageError(f"-D {name}: names starting with GL_ or containing __ are reserved by GLSL")


def parse_define_args(items) -> dict[str, str]:
    """['A', 'B=2'] (CLI -D values) -> {'A': '1', 'B': '2'}."""
    out: dict[str, str] = {}
    for item in items or ():
        name, _, value = item.partition("=")
        out[name.strip()] = value.strip() if "=" in item else "1"
    return out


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


class Preprocessor:
    """Reusable: keeps the scan cache, so a second run on unchanged files is warm."""

    def __init__(self, include_dirs=(), *, limits: Limits | None = None,
                 cache: SourceCache | None = None):
        self.limits = limits or Limits()
        if not 1 <= self.limits.max_include_depth <= 256:
            raise UsageError("max_include_depth must be between 1 and 256")
        self.cache = cache or SourceCache(max_file_bytes=self.limits.max_file_bytes)
        self.expansions: dict = {}   # see memo.py: include walks to replay
        self.walks_seen: dict = {}
        self.include_dirs = tuple(self.cache.loader.canonical(os.path.abspath(d)) for d in include_dirs)

    def preprocess(self, path: str, *, defines: dict | None = None, target: str | None = None,
                   unknown=()) -> Unit:
        # The walk allocates many small lists and frees none: collector passes are pure cost.
        enabled = gc.isenabled()
        gc.disable()
        try:
            return _Walk(self, path, defines or {}, target, unknown).run()
        finally:
            if enabled:
                gc.enable()


def preprocess(path, *, include_dirs=(), defines=None, target=None, unknown=(),
               limits: Limits | None = None, cache: SourceCache | None = None) -> Unit:
    """Flatten ``path`` into a Unit.  See Preprocessor for a reusable, cached instance."""
    return Preprocessor(include_dirs, limits=limits, cache=cache).preprocess(
        os.fspath(path), defines=defines, target=target, unknown=unknown)


class _Walk:
    def __init__(self, pp: Preprocessor, path: str, defines: dict, target, unknown):
        self.pp = pp
        self.cache = pp.cache
        self.loader = pp.cache.loader
        self.top = self.loader.canonical(os.path.abspath(path))
        self.roots = pp.include_dirs + (os.path.dirname(self.top),)
        self.target = target
        self.target_version = parse_target(target)
        self.defines = {str(k): str(v) for k, v in defines.items()}
        for name, value in self.defines.items():
            check_define_name(name)
            if "\n" in value:
                raise UsageError(f"-D {name}: value contains a newline")
        self.unknown = tuple(unknown)
        self.chunks: list[list[str]] = []
        self.omap = OriginMap()
        self.out_bytes = 0
        self.out_in_comment = False
        self.once: set[str] = set()
        self.maybe_once: set[str] = set()
        self.stack: list[list] = []     # [path, line of the #include being followed]
        self.files: dict[str, str] = {}
        self.sources: dict[str, list[str]] = {}
        self.unknown_depth = 0
        self.line_directives: list[LineDirective] = []
        self.define_lines: dict[str, int] = {}
        self.probes: list[str] = []
        self.version: int | None = None
        self.es: bool | None = None
        self.memo: dict = {}            # per walk: files do not change under one walk
        self.log_names: list[str] = []  # logs for the expansion memo (memo.py)
        self.log_once: list[str] = []
        self.log_scans: list = []
        self.log_probes: list[str] = []

    # -- output --------------------------------------------------------------------------
    def _sync_comment(self, inside: bool) -> None:
        """Open or close a comment so the next chunk starts in the state it was written in."""
        if inside != self.out_in_comment:
            self._emit_injected(["/*" if inside else "*/"], "comment fix-up")
            self.out_in_comment = inside

    def _grow(self, nbytes: int) -> None:
        self.out_bytes += nbytes
        if self.out_bytes > self.pp.limits.max_output_bytes:
            raise LimitExceededError(
                f"flattened output exceeds {self.pp.limits.max_output_bytes} bytes "
                f"(an include bomb? repeated includes without guards): {self._chain_text()}",
                self._site_of_top())

    def _emit_source(self, scan: FileScan, instance: int, start: int, end: int,
                     starts_in_comment: bool, ends_in_comment: bool, nbytes: int | None = None) -> None:
        self._sync_comment(starts_in_comment)
        self.chunks.append(scan.lines[start:end])
        self.omap.add_source(instance, start + 1, end - start)
        self._grow(nbytes if nbytes is not None else sum(map(len, scan.lines[start:end])) + end - start)
        self.out_in_comment = ends_in_comment

    def _emit_injected(self, lines: list[str], what: str, instance: int = -1, src_line: int = 0) -> None:
        self.chunks.append(lines)
        self.omap.add_injected(what, len(lines), instance, src_line)
        self._grow(sum(map(len, lines)) + len(lines))

    def _emit_rewritten(self, text: str, scan: FileScan, instance: int, d) -> None:
        """A directive we rewrote (``#elif`` -> ``#if``/``#else``): one line, mapped to ``d``."""
        self._sync_comment(False)
        self.chunks.append([text])
        self.omap.add_source(instance, d.line + 1, 1)
        self._grow(len(text) + 1)

    # -- helpers -------------------------------------------------------------------------
    def _site_of_top(self) -> Site | None:
        if len(self.stack) >= 2:
            path, line = self.stack[-2]
            return Site(path, line)
        return None

    def _chain(self) -> tuple[Site, ...]:
        return tuple(Site(p, l) for p, l in reversed(self.stack[:-1]))

    def _chain_text(self) -> str:
        parts = [str(Site(p, l)) for p, l in self.stack[:-1]] + [display_path(self.stack[-1][0])]
        if len(parts) > 12:
            parts = parts[:5] + [f"... {len(parts) - 10} more ..."] + parts[-5:]
        return " -> ".join(parts)

    # -- the walk ------------------------------------------------------------------------
    def run(self) -> Unit:
        scan = self.cache.get(self.top)
        items = scan.items
        first = next((k for k, it in enumerate(items) if not isinstance(it, CodeSpan)), None)
        version_item = None
        if first is not None and items[first].name == "version" and all(
                it.blank for it in items[:first]):
            version_item = first
        file_version = None
        if version_item is not None:
            d = items[version_item]
            m = _VERSION.match(d.rest)
            if m is None:
                raise PreprocessError(f"bad #version directive: '#version{d.rest}'", scan.site(d.line))
            profile = m.group(2)
            if profile not in (None, "es", "core", "compatibility"):
                raise PreprocessError(f"unknown #version profile '{profile}'", scan.site(d.line))
            file_version = (int(m.group(1)), profile == "es")
        if file_version and self.target_version and file_version[1] != self.target_version[1]:
            raise UsageError(
                f"{Site(self.top, items[version_item].line + 1)}: the file declares "
                f"'#version{items[version_item].rest.rstrip()}' but the target is {self.target}")
        self.version, self.es = file_version or self.target_version or (None, None)
        self._setup_macros(file_version, items[version_item].rest if version_item is not None else "")

        instance = self.omap.add_instance(self.top, None, 0)
        self.stack.append([self.top, 0])
        self.on_stack = {self.top}
        self.files[self.top] = scan.digest
        self.sources[self.top] = scan.lines
        # #version first (comments before it are dropped: ES forbids anything before it)
        start = 0
        if version_item is not None:
            d = items[version_item]
            self._emit_source(scan, instance, d.line, d.line + d.nlines, False, d.ends_in_comment)
            start = version_item + 1
        elif self.target_version:
            self._emit_injected([version_line(*self.target_version)], "version")
        inject_after = start - 1
        k = start
        while k < len(items):
            it = items[k]
            if isinstance(it, CodeSpan) and it.blank and not it.ends_in_comment:
                k += 1
            elif not isinstance(it, CodeSpan) and it.name == "extension":
                inject_after = k
                k += 1
            else:
                break
        self._walk_file(scan, instance, start, inject_after)
        return Unit(
            text="\n".join(itertools.chain.from_iterable(self.chunks)) + "\n",
            origin_map=self.omap, path=self.top, target=self.target, version=self.version,
            es=self.es, defines=dict(self.defines), files=self.files,
            tested=frozenset(self.table.tested), sources=self.sources,
            line_directives=tuple(self.line_directives), define_lines=self.define_lines,
            probes=tuple(self.probes))

    def _setup_macros(self, file_version, version_rest: str) -> None:
        known = self.version is not None
        self.table = MacroTable(target_known=known, log=self.log_names)
        defs = self.table.defs
        if known:
            defs["__VERSION__"] = Macro("__VERSION__", (str(self.version),), origin="target")
            if self.es:
                defs["GL_ES"] = Macro("GL_ES", ("1",), origin="target")
            elif self.version >= 150:
                compat = "compatibility" in version_rest
                name = "GL_compatibility_profile" if compat else "GL_core_profile"
                defs[name] = Macro(name, ("1",), origin="target")
        for name, value in self.defines.items():
            defs[name] = Macro(name, tuple(tokenize(value)), origin="define")
        for name in self.unknown:  # after -D: a caller may inject a value yet keep its branches
            defs[name] = UNKNOWN

    def _inject_defines(self) -> None:
        for name, value in self.defines.items():
            self.define_lines[name] = self.omap.line_count + 1
            self._emit_injected([f"#define {name} {value}".rstrip()], f"-D {name}={value}")

    def _walk_file(self, scan: FileScan, instance: int, start: int = 0, inject_after: int | None = None) -> None:
        frames: list[_Frame] = []
        items = scan.items
        if inject_after is not None and inject_after < start:
            self._inject_defines()
        lines = scan.lines
        chunks = self.chunks
        add_source = self.omap.add_source
        limit = self.pp.limits.max_output_bytes
        active = True
        for k in range(start, len(items)):
            it = items[k]
            if it.__class__ is CodeSpan:
                if active:  # inlined _emit_source: this is the hot path
                    if it.starts_in_comment != self.out_in_comment:
                        self._sync_comment(it.starts_in_comment)
                    chunks.append(lines[it.start:it.end])
                    add_source(instance, it.start + 1, it.end - it.start)
                    self.out_bytes += it.nbytes
                    if self.out_bytes > limit:
                        self._grow(0)
                    self.out_in_comment = it.ends_in_comment
            else:
                name = it.name
                if name in _CONDITIONALS:
                    self._conditional(scan, instance, frames, it, active)
                    active = not frames or frames[-1].taking
                elif active:
                    self._directive(scan, instance, it)
            if k == inject_after:
                self._inject_defines()
        if frames:
            raise PreprocessError(f"#{'if'} without #endif (the group starts here)", frames[-1].site)

    def _keep(self, scan, instance, d) -> None:
        self._emit_source(scan, instance, d.line, d.line + d.nlines, d.starts_in_comment, d.ends_in_comment)

    def _directive(self, scan: FileScan, instance: int, d) -> None:
        name = d.name
        site = scan.site(d.line)
        if name == "include":
            self._include(scan, instance, d, site)
        elif name == "define":
            macro = parse_define(d.rest, site)
            old = self.table.lookup(macro.name)
            if isinstance(old, Macro) and not old.same_definition(macro):
                where = f"-D {macro.name}" if old.origin == "define" else (
                    "the target" if old.origin == "target" else str(old.site))
                raise PreprocessError(
                    f"macro {macro.name} redefined with a different value (first defined by {where})",
                    site)
            self._set_macro(macro.name, macro)
            self._keep(scan, instance, d)
        elif name == "undef":
            target = d.rest.strip()
            self.table.lookup(target)  # an input: the effect depends on whether it was defined
            self._set_macro(target, None)
            self._keep(scan, instance, d)
        elif name == "pragma" and d.rest.strip() == "once":
            pass  # handled per file; drivers do not know it
        elif name == "extension" and d.rest.split(":")[0].strip() in _INCLUDE_EXTENSIONS:
            pass  # glslang's include extension: accepted, and removed for the drivers
        elif name == "version":
            where = "an included file" if len(self.stack) > 1 else "the middle of the file"
            raise PreprocessError(f"#version in {where}: it must be the first directive of the "
                                  "top-level file", site)
        elif name == "line":
            self._keep(scan, instance, d)
            parts = tokenize(d.rest)
            if parts and parts[0].isdigit():
                src = int(parts[1]) if len(parts) > 1 and parts[1].isdigit() else None
                self.line_directives.append(LineDirective(self.omap.line_count, int(parts[0]), src))
        else:
            self._keep(scan, instance, d)  # #error, #pragma, #extension: the driver's business

    def _set_macro(self, name: str, macro) -> None:
        defs = self.table.defs
        if macro is None:
            defs.pop(name, None)
        else:
            defs[name] = macro

    # -- conditionals --------------------------------------------------------------------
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

    # -- includes ------------------------------------------------------------------------
    def _include(self, scan: FileScan, instance: int, d, site: Site) -> None:
        spec = d.rest.strip()
        if len(spec) >= 2 and ((spec[0] == '"' and spec[-1] == '"') or (spec[0] == "<" and spec[-1] == ">")):
            name, quoted = spec[1:-1], spec[0] == '"'
        elif spec[:1] in ('"', "<"):
            raise PreprocessError(f"unterminated file name in #include {spec}", site, self._chain())
        else:
            raise PreprocessError(f'#include expects "file" or <file>, got {spec or "nothing"!r}',
                                  site, self._chain())
        if not name:
            raise PreprocessError("#include with an empty file name", site, self._chain())
        memo_key = (name, quoted, scan.path)
        hit = self.memo.get(memo_key)
        if hit is None:
            probes_before = len(self.log_probes)
            path = self._resolve(name, quoted, scan.path, site)
            try:
                child = self.cache.get(path, site)
            except PreprocessError as err:  # bad bytes or an open comment in the included file
                if not err.included_from:
                    err.included_from = (site,) + self._chain()
                raise
            hit = self.memo[memo_key] = (path, child, tuple(self.log_probes[probes_before:]))
        else:
            self.log_probes.extend(hit[2])
        path, child, _ = hit
        self.log_scans.append((path, child))
        self.log_once.append(path)
        self.stack[-1][1] = d.line + 1
        if path in self.on_stack:
            k = [p for p, _ in self.stack].index(path)
            chain = tuple(Site(p, l) for p, l in self.stack[k:])
            text = " -> ".join(str(s) for s in chain) + " -> " + display_path(path)
            kind = "includes itself" if len(chain) == 1 else "include cycle"
            raise IncludeCycleError(f"{kind}: {text}", site, chain)
        if path in self.once:
            return
        if len(self.stack) >= self.pp.limits.max_include_depth:
            self.stack.append([path, 0])
            msg = (f"include depth exceeds {self.pp.limits.max_include_depth}: {self._chain_text()}")
            self.stack.pop()
            raise LimitExceededError(msg, site)
        guard = child.guard
        if guard is not None:
            hit = self.table.lookup(guard)
            if isinstance(hit, Macro):
                self.table.tested.append(guard)
                return  # guarded and already defined: the whole file is a no-op
        self.files.setdefault(path, child.digest)
        self.sources.setdefault(path, child.lines)
        wrap = None
        if child.pragma_once:
            if self.unknown_depth or path in self.maybe_once:
                # included on a branch we cannot decide: let the driver skip repeats
                wrap = "SHADERKIT_ONCE_" + hashlib.sha1(path.encode()).hexdigest()[:12].upper()
                self.maybe_once.add(path)
            else:
                self.once.add(path)
        if len(self.omap.instances) > self.pp.limits.max_includes:
            self.stack.append([path, 0])
            msg = (f"more than {self.pp.limits.max_includes} #include expansions (an include bomb? "
                   f"repeated includes without guards): {self._chain_text()}")
            self.stack.pop()
            raise LimitExceededError(msg, site)
        memo_ok = not wrap and not self.unknown_depth and not self.out_in_comment
        store_key = (path, self.roots, self.es, self.version, self.table.target_known)
        if memo_ok:
            for entry in reversed(self.pp.expansions.get(store_key, ())):
                if memo.usable(self, entry):
                    memo.replay(self, entry, instance, d.line + 1)
                    return
        # record from the second walk on: a one-off (cold) run pays nothing for the memo
        seen = self.pp.walks_seen
        recording = memo.Recording(self) if memo_ok and seen.get(store_key) else None
        if memo_ok:
            seen[store_key] = seen.get(store_key, 0) + 1
        child_instance = self.omap.add_instance(path, instance, d.line + 1)
        self.stack.append([path, 0])
        self.on_stack.add(path)
        if wrap:
            self._sync_comment(False)
            self._emit_injected([f"#ifndef {wrap}", f"#define {wrap}"], "pragma once guard")
        try:
            self._walk_file(child, child_instance)
        except PreprocessError as err:  # an error in the child itself: say how it was reached
            if not err.included_from and err.site is not None and err.site.path == path:
                err.included_from = self._chain()
            raise
        if wrap:
            self._sync_comment(False)
            self._emit_injected(["#endif"], "pragma once guard")
        self.stack.pop()
        self.on_stack.discard(path)
        if recording is not None:
            memo.remember(self.pp.expansions, store_key, recording.finish(self, path, child))

    def _resolve(self, name: str, quoted: bool, including: str, site: Site) -> str:
        key = (name, quoted, os.path.dirname(including) if quoted else None, self.roots)
        loader = self.loader
        hit = self.cache.resolutions.get(key)
        if hit is not None and loader.stat_key(hit[0]) not in (None, "dir") and all(
                loader.stat_key(p) is None for p in hit[1]):
            self.probes.extend(hit[1])
            self.log_probes.extend(hit[1])
            return hit[0]
        if "\0" in name:
            raise PreprocessError("NUL byte in #include file name", site, self._chain())
        bases = ([os.path.dirname(including)] if quoted else []) + list(self.roots)
        if os.path.isabs(name):
            bases = [""]
        probes = []
        for base in bases:
            candidate = os.path.normpath(os.path.join(base, name))
            key_stat = loader.stat_key(candidate)
            if key_stat is None:
                probes.append(candidate)
                continue
            if key_stat == "dir":
                raise PreprocessError(f"#include \"{name}\" names a directory: {candidate}",
                                      site, self._chain())
            real = loader.canonical(candidate)
            if not any(real == r or real.startswith(r.rstrip(os.sep) + os.sep) for r in self.roots):
                raise IncludeEscapeError(
                    f"#include \"{name}\" resolves to {real}, outside every include root "
                    f"({', '.join(self.roots)})", site, self._chain())
            self.cache.resolutions[key] = (real, tuple(probes))
            self.probes.extend(probes)
            self.log_probes.extend(probes)
            return real
        where = ", ".join(dict.fromkeys(b for b in bases if b)) or "/"
        raise IncludeNotFoundError(f"cannot find include file \"{name}\" (searched {where})",
                                   site, self._chain(), probes)
