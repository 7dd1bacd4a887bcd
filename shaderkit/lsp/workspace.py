"""The language server's model of a shader project: unsaved buffers over the disk, the manifest,
and one analysis per edit (the programs that read the edited file, in the variants the declared
sets reach, compiled on the real compilers and mapped back to the files).

No LSP types here: findings are plain data that ``server.py`` turns into LSP diagnostics.
Every method of ``Project`` runs in the server's one compile thread (which owns the GL context).
"""

from __future__ import annotations

import hashlib
import os
import time
from dataclasses import dataclass, field

from ..check import error_diagnostic
from ..compilers import CompilerSet, drop_summaries
from ..errors import CompilerUnavailableError, ManifestError, ShaderSourceError, Site, SourceReadError
from ..preprocess import Preprocessor
from ..programs import Manifest
from ..source import SourceCache
from ..splice import code_only_edit
from ..variants import VariantResolver
from .graph import IncludeGraph, stage_roots
from .overlay import MANIFEST, OverlayLoader, find_root, load_manifest_text  # noqa: F401

STAGE_SUFFIXES = (".vert", ".frag", ".geom", ".comp")
DEFAULT_CAP = 64


@dataclass
class Finding:
    """One diagnostic at an original file's line, seen in one or more contexts (program/variant/target)."""
    path: str
    line: int                  # 1-based
    column: int | None         # 1-based
    severity: str              # error / warning / note / info
    message: str
    contexts: list[str] = field(default_factory=list)
    related: tuple = ()        # ((path, line, message), ...)
    source_line: str | None = None

    def group_key(self) -> tuple:
        return (self.path, self.line, self.column, self.severity, self.message)


@dataclass
class Analysis:
    """What one edit produced: findings per owner ("program NAME", "file PATH", "manifest")."""
    owners: dict[str, list[Finding]] = field(default_factory=dict)
    reset: bool = False                     # the manifest changed: owners not listed are gone
    logs: list[str] = field(default_factory=list)
    unavailable: list[str] = field(default_factory=list)   # compiler-missing messages
    compiled: int = 0
    capped: bool = False


def _variant_label(key, program) -> str:
    defaults = {a.name: a.default for a in program.axes}
    diff = [f"{k}={v}" for k, v in key.values if defaults.get(k) != v]
    return ",".join(diff) or "default"


class Project:
    """One programs.toml (or a folder without one): manifest, preprocessor, resolver, compilers."""

    def __init__(self, root: str, *, cap: int = DEFAULT_CAP, compilers: CompilerSet | None = None):
        self.root = os.path.realpath(root)
        self.manifest_path = os.path.join(self.root, MANIFEST)
        self.cap = cap
        self.loader = OverlayLoader()
        self.cache = SourceCache(self.loader)
        self.compilers = compilers or CompilerSet()
        self.manifest: Manifest | None = None
        self.manifest_error: ManifestError | None = None
        self._manifest_key = None
        self.resolver: VariantResolver | None = None
        self.pp = Preprocessor([self.root], cache=self.cache)
        self._done: dict = {}     # this analysis: ident -> (diagnostics, units) already compiled
        self._unreported_reset = False   # a manifest reload that no analysis has reported yet
        self.warm_complete = False       # every program's reachable variants resolved (``warm``)

    # -- state ---------------------------------------------------------------------------
    def _manifest_text(self) -> tuple[str | None, str | None]:
        data = self.loader.buffers.get(self.manifest_path)
        try:
            if data is None:
                with open(self.manifest_path, "rb") as fh:
                    data = fh.read()
        except OSError:
            return None, None
        try:
            return data.decode("utf-8"), None
        except UnicodeDecodeError as err:
            return None, f"not valid UTF-8 ({err.reason})"

    def sync(self, buffers: dict, saved=()) -> bool:
        """Take the editor's buffers (and files changed on disk); reload the manifest if it
        changed.  True: the manifest was reloaded (every program is new)."""
        changed = {p for p in self.loader.set_buffers(buffers) if self._differs(p)}
        changed |= {os.path.realpath(p) for p in saved}
        old_scans = {p: self.cache.invalidate(p) for p in changed}
        self.cache.resolutions.clear()
        text, bad = self._manifest_text()
        key = (text, bad, os.path.exists(self.manifest_path))
        if key != self._manifest_key:
            self._manifest_key = key
            self.manifest = self.manifest_error = None
            if text is not None:
                try:
                    self.manifest = load_manifest_text(self.manifest_path, text)
                except ManifestError as err:
                    self.manifest_error = err
            elif bad is not None:
                self.manifest_error = ManifestError(f"cannot read {self.manifest_path}: {bad}",
                                                    Site(self.manifest_path, 1, 1))
            self.resolver = VariantResolver(self.manifest, self.pp) if self.manifest else None
            self._unreported_reset = True
            self.warm_complete = False
            return True
        changed.discard(self.manifest_path)
        if changed and self.resolver is not None:
            # code-only edits keep the variant tree and splice the new lines in (as build does)
            keep = {p: old for p, old in old_scans.items() if old is not None and self._code_only(old, p)}
            self.resolver.invalidate_files(changed, keep_axis_scans=set(keep), old_scans=keep)
        return False

    def _differs(self, path: str) -> bool:
        """Whether a buffer that opened, closed or changed makes the resolved variants stale:
        not when the variants read exactly these bytes (a file opened as it is on disk), so
        what was resolved (the warm-up's work) stays."""
        if self.resolver is None:
            return True
        for leaf in self.resolver.by_file.get(path, ()):
            unit = self.resolver.units.get(leaf)
            if unit is None or path not in unit.files:
                return True   # a probe (the file was missing) or a dropped unit: redo
            try:
                data = self.loader.read(path)
            except SourceReadError:
                return True
            return hashlib.sha1(data).hexdigest() != unit.files[path]
        return True

    def _code_only(self, old_scan, path: str) -> bool:
        try:
            new_scan = self.cache.get(path)
        except (ShaderSourceError, SourceReadError):
            return False
        return code_only_edit(old_scan, new_scan, self.manifest.axes)

    # -- analysis ------------------------------------------------------------------------
    def analyse(self, path: str, buffers: dict, *, saved: bool = False, partial=None, stop=None) -> Analysis:
        """``partial(analysis)``: called with the default variants' findings before the others are
        compiled; ``stop()``: true when a newer edit makes going on pointless."""
        started = time.perf_counter()
        path = os.path.realpath(path)
        self.sync(buffers, saved=[path] if saved else ())
        out = Analysis(reset=self._unreported_reset)
        self._unreported_reset = False
        out.owners["manifest"] = []
        if self.manifest_error is not None:
            err = self.manifest_error
            site = err.site or Site(self.manifest_path, 1, 1)
            out.owners["manifest"] = [Finding(site.path or self.manifest_path, site.line or 1, site.column,
                                              "error", err.message)]
        self._done = {}
        if path == self.manifest_path:   # the manifest itself: recheck every program's default variants
            if self.manifest is not None:
                for name in self.manifest.programs:
                    self._check_program(name, out)
            return out
        if self.manifest is not None:
            # only the programs whose include trees (any branch) hold the file can read it;
            # first their default variants, published at once; then every reachable variant
            only = self._candidates(path)
            first = self._programs_reading(path, out, defaults_only=True, only=only)
            if first:
                self._compile(first, out)
                if partial is not None:
                    partial(out)
            if stop and stop():
                return out
            programs = self._programs_reading(path, out, only=only, stop=stop)
            if stop and stop():
                return out
        else:
            programs = {}
        if not programs:
            out.owners[f"file {path}"] = self._standalone(path)
        else:
            out.owners[f"file {path}"] = []
            self._compile(programs, out, stop, focus=path)
            if stop and stop():
                return out
        out.logs.append(f"checked {os.path.relpath(path, self.root)}: {out.compiled} distinct programs of "
                        f"{len(programs)} program{'s' if len(programs) != 1 else ''} compiled in "
                        f"{time.perf_counter() - started:.2f} s")
        return out

    def _candidates(self, path: str) -> set[str] | None:
        """The programs whose stage files include ``path`` on some branch (the include graph,
        as the preprocessor resolves it); None: every program (the graph could not be read)."""
        try:
            graph = IncludeGraph(self.cache, [self.root])
            found = set()
            for name, program in self.manifest.programs.items():
                for stage in program.stages:
                    top = self.loader.canonical(self.manifest.stage_path(program, stage))
                    if path in graph.closure(top, stage_roots(self.manifest, self.root, top)):
                        found.add(name)
                        break
            return found
        except Exception:  # noqa: BLE001 - no shortcut then: resolve every program
            return None

    def warm(self, buffers: dict, stop) -> bool:
        """Resolve every program's reachable variants ahead of the first edit (the cold cost of
        an analysis), and make the GL context; between two resolves, return False as soon as
        ``stop()`` (an analysis is waiting).  True: everything is resolved."""
        self.sync(buffers)
        if self.manifest is None or self.warm_complete:
            self.warm_complete = True   # nothing (more) to resolve until the manifest changes
            return True
        try:
            _ = self.compilers.mesa().ctx   # the one GL context, made in this (the compile) thread
        except CompilerUnavailableError:
            pass
        work = []
        for program in self.manifest.programs.values():   # the defaults first, then the rest
            work += [(program, self.resolver.key(program), t) for t in self.manifest.targets]
        for program in self.manifest.programs.values():
            try:
                keys = self.resolver.reachable_keys(program)
            except ShaderSourceError:
                continue
            work += [(program, k, t) for t in self.manifest.targets for k in keys]
        for program, key, target in work:
            if stop():
                return False
            try:
                self.resolver.resolve(key, target)
            except ShaderSourceError:
                pass
        self.warm_complete = True
        return True

    def _programs_reading(self, path: str, out: Analysis, defaults_only: bool = False, only=None,
                          stop=None) -> dict:
        """{program: [(target, key, build or error)]} for the programs whose reachable variants
        read ``path`` (of the programs ``only`` names, if given)."""
        found = {}
        for name, program in self.manifest.programs.items():
            if only is not None and name not in only:
                continue
            items, reads = [], False
            try:
                keys = self.resolver.reachable_keys(program)
            except ShaderSourceError as err:
                out.logs.append(f"{name}: {err}")
                continue
            default = self.resolver.key(program)
            keys = [default] + ([] if defaults_only else [k for k in keys if k != default])
            for target in self.manifest.targets:
                for key in keys:
                    if stop and stop():
                        return found
                    try:
                        build = self.resolver.resolve(key, target)
                    except ShaderSourceError as err:
                        sites = [err.site] + list(getattr(err, "included_from", ()))
                        reads = reads or any(s is not None and s.path == path for s in sites)
                        items.append((target, key, err))
                        continue
                    reads = reads or any(path in u.files or path in u.probes for u in build.units.values())
                    items.append((target, key, build))
            if reads:
                found[name] = items
        return found

    def _check_program(self, name: str, out: Analysis) -> None:
        """The program's default variant on every target (after a manifest edit)."""
        program = self.manifest.programs[name]
        items = []
        for target in self.manifest.targets:
            key = self.resolver.key(program)
            try:
                items.append((target, key, self.resolver.resolve(key, target)))
            except ShaderSourceError as err:
                items.append((target, key, err))
        self._compile({name: items}, out)

    def _choose(self, idents: list, first: int, groups: dict, focus: str | None) -> list:
        """At most ``cap`` programs: the defaults, then greedily the ones that compile lines of
        ``focus`` (the edited file) no program chosen so far compiles, then round-robin."""
        if len(idents) <= self.cap:
            return idents
        chosen = idents[:first]
        if focus is not None:
            lines = {i: self._lines(groups[i][0][1], focus) for i in idents}
            covered = set().union(*(lines[i] for i in chosen))
            left = [i for i in idents[first:] if lines[i] - covered]
            while left and len(chosen) < self.cap:
                best = max(left, key=lambda i: len(lines[i] - covered))
                gain = lines[best] - covered
                if not gain:
                    break
                chosen.append(best)
                covered |= gain
                left.remove(best)
        taken = set(chosen)
        chosen += [i for i in idents if i not in taken][:max(0, self.cap - len(chosen))]
        return chosen

    @staticmethod
    def _lines(build, path: str) -> frozenset:
        """Lines of ``path`` that a build's stage texts contain."""
        if isinstance(build, ShaderSourceError):
            return frozenset()
        out = set()
        for unit in build.units.values():
            om = unit.origin_map
            for run in om.runs:
                if run.injected is None and run.instance >= 0 and om.instances[run.instance].path == path:
                    out.update(range(run.src_start, run.src_start + run.count))
        return frozenset(out)

    def _compile(self, programs: dict, out: Analysis, stop=None, focus: str | None = None) -> None:
        # distinct programs in round-robin order over (program, target): defaults first
        queues = []
        for name, items in programs.items():
            out.owners[f"program {name}"] = []
            for target in self.manifest.targets:
                queues.append([(name, t, k, b) for t, k, b in items if t == target])
        groups: dict[tuple, list] = {}
        everything: list[tuple] = []
        depth = max((len(q) for q in queues), default=0)
        for k in range(depth):
            for q in queues:
                if k < len(q):
                    name, target, key, build = q[k]
                    ident = (name, target, "error:" + str(build) if isinstance(build, ShaderSourceError)
                             else build.program_hash)
                    if ident not in groups:
                        groups[ident] = []
                        everything.append(ident)
                    groups[ident].append((key, build))
        order = self._choose(everything, len(queues), groups, focus)
        if len(order) < len(everything):
            out.capped = True
            out.logs.append(f"compiled {len(order)} of {len(everything)} distinct programs reading the file "
                            f"(cap {self.cap}); the other variants are not checked on this edit")
        first = order[:len(queues)]   # one distinct program per (program, target): the defaults
        for ident in [i for i in order if i in self._done]:   # compiled in this analysis already
            self._add(out, ident, self._context(ident, groups)[0], *self._done[ident])
        self._compile_full([i for i in first if i not in self._done], groups, out)
        rest = [i for i in order[len(first):] if i not in self._done]
        if rest and not (stop and stop()):
            self._compile_fast(rest, groups, out, stop)

    def _context(self, ident, groups) -> tuple[str, object]:
        name, target, _ = ident
        keys = [k for k, _ in groups[ident]]
        context = f"program {name}, variant {_variant_label(keys[0], self.manifest.programs[name])}, target {target}"
        if len(keys) > 1:
            context += f" (+{len(keys) - 1} more variant{'s' if len(keys) > 2 else ''})"
        return context, groups[ident][0][1]

    def _add(self, out: Analysis, ident, context: str, diags, units) -> None:
        self._done[ident] = (diags, units)
        out.owners[f"program {ident[0]}"] += [self._finding(d, units, context) for d in diags]

    def _unavailable(self, out: Analysis, err) -> None:
        if str(err) not in out.unavailable:
            out.unavailable.append(str(err))

    def _compile_full(self, idents, groups, out: Analysis) -> None:
        """As ``check`` compiles: linked, gl330 on Mesa with glslang's second opinion."""
        for ident in idents:
            context, build = self._context(ident, groups)
            if isinstance(build, ShaderSourceError):
                self._add(out, ident, context, [error_diagnostic(build)], {})
                continue
            try:
                diags = self.compilers.compile(build.units, ident[1])
            except CompilerUnavailableError as err:
                self._unavailable(out, err)
                continue
            out.compiled += 1
            self._add(out, ident, context, diags, build.units)

    def _compile_fast(self, idents, groups, out: Analysis, stop) -> None:
        """The other variants: gl330 on Mesa (a millisecond each); es300 stage texts in one
        unlinked glslangValidator run (distinct texts only)."""
        batch: dict[tuple, tuple] = {}     # (stage, canonical hash) -> (stage, unit)
        es = []
        for ident in idents:
            if stop and stop():
                return
            context, build = self._context(ident, groups)
            if isinstance(build, ShaderSourceError):
                self._add(out, ident, context, [error_diagnostic(build)], {})
            elif ident[1].startswith("es"):
                es.append((ident, context, build))
                for stage, unit in build.units.items():
                    batch.setdefault((stage, unit.canonical_hash), (stage, unit))
            else:
                try:
                    diags = self.compilers.mesa().compile(build.units).diagnostics
                except CompilerUnavailableError as err:
                    self._unavailable(out, err)
                    continue
                out.compiled += 1
                self._add(out, ident, context, diags, build.units)
        if not es or (stop and stop()):
            return
        try:
            results = self.compilers.glslang().compile_many(list(batch.values()))
        except CompilerUnavailableError as err:
            self._unavailable(out, err)
            return
        by_text = dict(zip(batch, results))
        for ident, context, build in es:
            diags = [d for stage, unit in build.units.items()
                     for d in by_text[(stage, unit.canonical_hash)].diagnostics]
            out.compiled += 1
            self._add(out, ident, context, drop_summaries(diags), build.units)

    def _finding(self, d, units: dict, context: str) -> Finding:
        path, line = d.path, d.line
        if path is None or line is None or line < 1 or path.startswith("<"):
            stage = d.stage if d.stage in units else next(iter(units), None)
            path = units[stage].path if stage else self.manifest_path
            line = 1
        related = tuple((p, n, "included from here") for p, n in d.included_from)
        if d.injected:
            related += ((self.manifest_path, 1, f"injected: {d.injected}"),)
        return Finding(path, line, d.column, d.severity, d.message, [context], related, d.source_text)

    def _standalone(self, path: str) -> list[Finding]:
        """A file no program reads: preprocess-only errors (stage files) and one note saying so."""
        where = (f"no program in {self.manifest_path} reads this file" if self.manifest is not None
                 else f"no {MANIFEST} found above this file" if not os.path.exists(self.manifest_path)
                 else f"{MANIFEST} has errors")
        found = [Finding(path, 1, None, "info", f"{where}: only preprocessing is checked")]
        if os.path.splitext(path)[1] in STAGE_SUFFIXES:
            targets = self.manifest.targets if self.manifest is not None else ("gl330",)
            for target in targets:
                try:
                    self.pp.preprocess(path, target=target)
                except ShaderSourceError as err:
                    d = error_diagnostic(err)
                    found.append(self._finding(d, {}, f"preprocess only, target {target}"))
                except Exception as err:  # noqa: BLE001 - a usage error (no #version ...) is a note
                    found.append(Finding(path, 1, None, "info", str(err), [f"target {target}"]))
        else:
            try:
                self.cache.get(path)   # decoding errors still show
            except ShaderSourceError as err:
                found.append(self._finding(error_diagnostic(err), {}, "reading"))
            except SourceReadError:
                pass
        return found
