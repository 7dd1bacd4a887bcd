"""The preprocessor: includes, include-once, conditionals, define injection -> ``Unit``.

::

    file --scan (cached)--> items --walk--> output lines + OriginMap --> Unit
                              |              ^
              #include -------+--resolve-----+  (once, cycles, roots, limits)
              #if/#elif ------+--evaluate: 1 -> keep branch, drop directives
                                           0 -> drop branch (includes not resolved)
                                           unknown -> keep the directives and every branch

The walk lives here; its conditional groups in ``conditionals.py``, its includes (resolution,
include-once, cycles, the expansion memo) in ``includes.py``.

Removed lines are dropped, not blanked: the origin map records where every output line
came from, so nothing needs to stay at its old position.
"""

from __future__ import annotations

import bisect
import itertools
import os
import re
from dataclasses import dataclass

from . import line_macros
from .conditionals import ConditionalsMixin
from .errors import LimitExceededError, PreprocessError, ShaderkitError, Site, UsageError
from .expr import UNKNOWN, Macro, MacroTable, parse_define, tokenize
from .includes import IncludesMixin
from .origin import OriginMap
from .paths import display_path
from .source import CodeSpan, FileScan, SourceCache
from .unit import LineDirective, Unit

_CONDITIONALS = frozenset({"if", "ifdef", "ifndef", "elif", "else", "endif"})
_TARGET = re.compile(r"(gl|es)(\d{3})\Z")
_DEFINE_NAME = re.compile(r"[A-Za-z_]\w*\Z")
_INCLUDE_EXTENSIONS = ("GL_GOOGLE_include_directive", "GL_GOOGLE_cpp_style_line_directive")
_VERSION = re.compile(r"\s*(\d+)\s*(\w+)?\s*\Z")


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


MAX_REMEMBERED_CALLS = 4096


class Preprocessor:
    """Reusable: keeps the scan cache, so a second run on unchanged files is warm, and each
    call's last Unit, so a run after a code-only edit splices the new lines in (splice.py)."""

    def __init__(self, include_dirs=(), *, limits: Limits | None = None,
                 cache: SourceCache | None = None):
        self.limits = limits or Limits()
        if not 1 <= self.limits.max_include_depth <= 256:
            raise UsageError("max_include_depth must be between 1 and 256")
        self.cache = cache or SourceCache(max_file_bytes=self.limits.max_file_bytes)
        self.expansions: dict = {}   # see memo.py: include walks to replay
        self.walks_seen: dict = {}
        self.last_units: dict = {}   # call -> (its last Unit, the scans it read): the edit path
        self.include_dirs = tuple(self.cache.loader.canonical(os.path.abspath(d)) for d in include_dirs)

    def preprocess(self, path: str, *, defines: dict | None = None, target: str | None = None,
                   unknown=(), decided: dict | None = None) -> Unit:
        """``decided``: values that decide conditionals but get no ``#define`` line, for names
        the flattened text does not use (the caller checks; the variant tree does)."""
        # No gc.disable() here: it is process-wide (the server's other threads) and measured
        # to buy nothing (benchmarks/RESULTS.md).
        call = (path, tuple((defines or {}).items()), target, tuple(unknown), tuple((decided or {}).items()))
        last = self.last_units.pop(call, None)
        hit = self._up_to_date(*last) if last is not None else None
        if hit is None:
            unit = _Walk(self, path, defines or {}, target, unknown, decided or {}).run()
            hit = unit, {p: self.cache.get(p) for p in unit.files}
        if len(self.last_units) >= MAX_REMEMBERED_CALLS:
            self.last_units.pop(next(iter(self.last_units)))
        self.last_units[call] = hit
        return hit[0]

    def _up_to_date(self, unit: Unit, scans: dict) -> tuple[Unit, dict] | None:
        """``unit`` again when nothing it read changed, spliced when only code lines did (the
        same directives: ``splice.same_structure``), with the scans it read; else None."""
        from .splice import same_structure, splice_unit

        stat = self.cache.loader.stat_key
        if any(stat(p) is not None for p in unit.probes):
            return None   # an include would now resolve elsewhere
        now = {}
        for p, old in scans.items():
            try:
                new = now[p] = self.cache.get(p)
            except ShaderkitError:
                return None   # vanished or unreadable: the walk reports it properly
            if new is not old:
                if not same_structure(old, new) or (unit := splice_unit(unit, p, old, new)) is None:
                    return None
        return unit, now


def preprocess(path, *, include_dirs=(), defines=None, target=None, unknown=(),
               limits: Limits | None = None, cache: SourceCache | None = None) -> Unit:
    """Flatten ``path`` into a Unit.  See Preprocessor for a reusable, cached instance."""
    return Preprocessor(include_dirs, limits=limits, cache=cache).preprocess(
        os.fspath(path), defines=defines, target=target, unknown=unknown)


class _Walk(ConditionalsMixin, IncludesMixin):
    def __init__(self, pp: Preprocessor, path: str, defines: dict, target, unknown, decided=None):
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
        self.decided = {str(k): str(v) for k, v in (decided or {}).items()}
        for name in self.decided:
            check_define_name(name)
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
        self.line_numbering: dict[int, tuple[int, int]] = {}   # instance -> (0-based line, its number)
        self.uncertain_numbering: set[int] = set()   # instances with a #line in an undecided group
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
        if text.startswith("#if"):
            line_macros.kept_condition(self, d.rest)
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
        defs = self.table.defs
        line_names = None
        if line_macros.SEEN in defs:   # for the edit path: the names a code edit must not use
            line_names = line_macros.defined_names([scan] + [s for _, s in self.log_scans]) | set(
                self.defines) | set(self.decided)
        return Unit(
            text="\n".join(itertools.chain.from_iterable(self.chunks)) + "\n",
            origin_map=self.omap, path=self.top, target=self.target, version=self.version,
            es=self.es, defines=dict(self.defines), files=self.files,
            tested=frozenset(self.table.tested), sources=self.sources,
            line_directives=tuple(self.line_directives), define_lines=self.define_lines,
            probes=tuple(self.probes), decided=dict(self.decided), line_macros=line_names,
            line_positions=line_macros.KEPT in defs, line_unknown=line_macros.UNSURE in defs)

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
        for name, value in self.decided.items():
            defs[name] = Macro(name, tuple(tokenize(value)), origin="define")
        for name, value in self.defines.items():
            defs[name] = Macro(name, tuple(tokenize(value)), origin="define")
        if any(line_macros.body_reaches_line(m.body) for m in defs.values()):
            defs[line_macros.SEEN] = line_macros.MARK
        for name in self.unknown:  # after -D: a caller may inject a value yet keep its branches
            defs[name] = UNKNOWN
            defs[line_macros.DECLARED + name] = line_macros.MARK

    def _inject_defines(self) -> None:
        for name, value in self.defines.items():
            self.define_lines[name] = self.omap.line_count + 1
            self._emit_injected([f"#define {name} {value}".rstrip()], f"-D {name}={value}")

    def _walk_file(self, scan: FileScan, instance: int, start: int = 0, inject_after: int | None = None) -> None:
        frames: list = []   # conditionals._Frame, innermost last
        items = scan.items
        if inject_after is not None and inject_after < start:
            self._inject_defines()
        lines = scan.lines
        chunks = self.chunks
        add_source = self.omap.add_source
        limit = self.pp.limits.max_output_bytes
        active = True
        # __LINE__ through macros (line_macros.py): whether one can be reached is an input of
        # this file's walk (the expansion memo records it) and changes only at directives
        self.log_names.append(line_macros.SEEN)
        reach = line_macros.SEEN in self.table.defs
        uses = scan.line_macro_lines
        for k in range(start, len(items)):
            it = items[k]
            if it.__class__ is CodeSpan:
                if active:  # inlined _emit_source: this is the hot path
                    if it.starts_in_comment != self.out_in_comment:
                        self._sync_comment(it.starts_in_comment)
                    if reach or uses and bisect.bisect_left(uses, it.start) < bisect.bisect_left(uses, it.end):
                        chunks.append(line_macros.span_lines(self, scan, instance, it))
                    else:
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
                reach = line_macros.SEEN in self.table.defs
            if k == inject_after:
                self._inject_defines()
        if frames:
            raise PreprocessError(f"#{'if'} without #endif (the group starts here)", frames[-1].site)

    def _keep(self, scan, instance, d) -> None:
        if d.name in ("if", "elif"):   # kept for the driver to evaluate
            line_macros.kept_condition(self, d.rest)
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
            if ("__LINE__" in d.rest or "##" in d.rest) and line_macros.body_reaches_line(macro.body):
                self.table.defs[line_macros.SEEN] = line_macros.MARK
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
            # Neutralised: kept as a comment, so every driver line stays unique in the flattened
            # text and maps exactly through the origin map; __LINE__ after it still counts from N.
            parts = tokenize(d.rest)
            if parts and parts[0].isdigit():
                modern = self.es or (self.version or 110) >= 330
                self.line_numbering[instance] = (d.line + d.nlines, int(parts[0]) + (0 if modern else 1))
                if self.unknown_depth:   # numbers after it depend on the branch the driver takes
                    self.uncertain_numbering.add(instance)
            self._sync_comment(False)
            neutral = [f"// {text}" if k == 0 else "//" for k, text in enumerate(scan.lines[d.line:d.line + d.nlines])]
            self._emit_injected(neutral, "#line, neutralised", instance, d.line + 1)
        else:
            self._keep(scan, instance, d)  # #error, #pragma, #extension: the driver's business

    def _set_macro(self, name: str, macro) -> None:
        defs = self.table.defs
        if macro is None:
            defs.pop(name, None)
        else:
            defs[name] = macro
