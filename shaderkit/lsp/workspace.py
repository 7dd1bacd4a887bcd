"""The language server's model of a shader project: unsaved buffers over the disk, the manifest,
and one analysis per edit (the programs that read the edited file, in the variants the declared
sets reach, compiled on the real compilers and mapped back to the files).

No LSP types here: findings are plain data that ``server.py`` turns into LSP diagnostics.
Every method of ``Project`` runs in the server's one compile thread (which owns the GL context).

This module keeps the project's state in step with the editor and decides what an edit checks;
``findings.py`` holds what an analysis reports, ``compile_round.py`` how its programs are chosen
and compiled.
"""

from __future__ import annotations

import hashlib
import os
import time

from ..check import error_diagnostic
from ..compilers import CompilerSet
from ..errors import CompilerUnavailableError, ManifestError, ShaderSourceError, Site, SourceReadError
from ..preprocess import Preprocessor
from ..programs import Manifest
from ..source import SourceCache
from ..splice import code_only_edit
from ..variants import VariantResolver
from .compile_round import CompileRound
from .findings import Analysis, Finding, finding_from_diagnostic
from .graph import IncludeGraph, programs_reaching
from .overlay import MANIFEST, OverlayLoader, load_manifest_text

STAGE_SUFFIXES = (".vert", ".frag", ".geom", ".comp")
DEFAULT_CAP = 64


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
        compiles = CompileRound(self.compilers, self.manifest, self.cap, self.manifest_path)
        if path == self.manifest_path:   # the manifest itself: recheck every program's default variants
            if self.manifest is not None:
                for name in self.manifest.programs:
                    self._check_program(name, out, compiles)
            return out
        if self.manifest is not None:
            # only the programs whose include trees (any branch) hold the file can read it;
            # first their default variants, published at once; then every reachable variant
            only = self._candidates(path)
            first = self._programs_reading(path, out, defaults_only=True, only=only)
            if first:
                compiles.compile(first, out)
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
            compiles.compile(programs, out, stop, focus=path)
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
            return {name for name, _, _ in programs_reaching(graph, self.manifest, path)}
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

    def _check_program(self, name: str, out: Analysis, compiles: CompileRound) -> None:
        """The program's default variant on every target (after a manifest edit)."""
        program = self.manifest.programs[name]
        items = []
        for target in self.manifest.targets:
            key = self.resolver.key(program)
            try:
                items.append((target, key, self.resolver.resolve(key, target)))
            except ShaderSourceError as err:
                items.append((target, key, err))
        compiles.compile({name: items}, out)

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
                    found.append(finding_from_diagnostic(d, {}, f"preprocess only, target {target}",
                                                         self.manifest_path))
                except Exception as err:  # noqa: BLE001 - a usage error (no #version ...) is a note
                    found.append(Finding(path, 1, None, "info", str(err), [f"target {target}"]))
        else:
            try:
                self.cache.get(path)   # decoding errors still show
            except ShaderSourceError as err:
                found.append(finding_from_diagnostic(error_diagnostic(err), {}, "reading",
                                                     self.manifest_path))
            except SourceReadError:
                pass
        return found
