"""The project's include graph, read the way the build core reads it: ``#include`` directives
from the core's file scans (``source.py``: comments and continuations honoured, so an
``#include`` inside a comment is none), names parsed and resolved as ``includes.py`` does (the
including file's folder for quoted names, then the roots; absolute names as they are).

Every branch counts: an ``#include`` under an ``#if`` is an edge whatever the condition (which
variants take it is the resolver's business).  Paths are canonical (the loader's); lines and
columns 0-based, as LSP counts them.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ..errors import ShaderkitError
from ..source import Directive, SourceCache
from .navigation import source_files


@dataclass(frozen=True)
class IncludeSite:
    path: str              # the including file
    line: int              # 0-based
    start: int             # the file name's columns (inside the quotes)
    end: int
    name: str
    quoted: bool
    target: str | None     # the resolved file, None when it resolves nowhere


def parse_spec(rest: str) -> tuple[str, bool] | None:
    """``"file"`` or ``<file>`` after ``#include`` -> (name, quoted); None if malformed."""
    spec = rest.strip()
    if len(spec) >= 2 and ((spec[0] == '"' and spec[-1] == '"') or (spec[0] == "<" and spec[-1] == ">")):
        name = spec[1:-1]
        return (name, spec[0] == '"') if name and "\0" not in name else None
    return None


class IncludeGraph:
    """Include sites per file and the closures of stage files, over one ``SourceCache``."""

    def __init__(self, cache: SourceCache, roots):
        self.cache = cache
        self.loader = cache.loader
        self.roots = tuple(dict.fromkeys(self.loader.canonical(os.path.abspath(r)) for r in roots))

    # -- one file ------------------------------------------------------------------------
    def resolve(self, name: str, quoted: bool, including: str, roots=None) -> str | None:
        roots = self.roots if roots is None else roots
        name = name.replace("\\", "/")
        bases = [""] if os.path.isabs(name) else ([os.path.dirname(including)] if quoted else []) + list(roots)
        for base in bases:
            candidate = os.path.normpath(os.path.join(base, name))
            key = self.loader.stat_key(candidate)
            if key is None:
                continue
            if key == "dir":
                return None
            real = self.loader.canonical(candidate)
            if not any(real == r or real.startswith(r.rstrip(os.sep) + os.sep) for r in roots):
                return None
            return real
        return None

    def sites(self, path: str, roots=None) -> list[IncludeSite]:
        """The ``#include`` directives of ``path`` (every branch), resolved."""
        try:
            scan = self.cache.get(path)
        except ShaderkitError:
            return []
        out = []
        for it in scan.items:
            if not isinstance(it, Directive) or it.name != "include":
                continue
            spec = parse_spec(it.rest)
            if spec is None:
                continue
            name, quoted = spec
            text = scan.lines[it.line] if it.line < len(scan.lines) else ""
            start = text.find(name, max(it.name_column, 0))
            if start < 0:
                start, end = 0, len(text)
            else:
                end = start + len(name)
            out.append(IncludeSite(path, it.line, start, end, name, quoted,
                                   self.resolve(name, quoted, path, roots)))
        return out

    def site_at(self, path: str, line: int) -> IncludeSite | None:
        return next((s for s in self.sites(path) if s.line == line), None)

    # -- the project ---------------------------------------------------------------------
    def closure(self, top: str, roots=None, limit: int = 2000) -> dict[str, IncludeSite | None]:
        """Every file ``top`` includes, transitively: {path: the site that first reached it}."""
        top = self.loader.canonical(top)
        seen: dict[str, IncludeSite | None] = {top: None}
        todo = [top]
        while todo and len(seen) < limit:
            p = todo.pop(0)
            for site in self.sites(p, roots):
                if site.target is not None and site.target not in seen:
                    seen[site.target] = site
                    todo.append(site.target)
        return seen

    @staticmethod
    def chain(closure: dict, path: str) -> list[IncludeSite]:
        """The include sites from the closure's top down to ``path``."""
        out = []
        site = closure.get(path)
        while site is not None and len(out) < 256:
            out.append(site)
            site = closure.get(site.path)
        return out[::-1]

    def files(self, extra=()) -> list[str]:
        """The source files under the roots, and ``extra`` (open buffers) under them."""
        found = {}
        for root in self.roots:
            for p in source_files(root):
                found[p] = None
        for p in extra:
            p = self.loader.canonical(p)
            if any(p.startswith(r.rstrip(os.sep) + os.sep) for r in self.roots):
                found[p] = None
        return list(found)

    def includers(self, target: str, extra=()) -> list[IncludeSite]:
        """Every ``#include`` in the project that resolves to ``target``, by file and line."""
        target = self.loader.canonical(target)
        out = [s for p in self.files(extra) for s in self.sites(p) if s.target == target]
        return sorted(out, key=lambda s: (s.path, s.line))


def stage_roots(manifest, root: str, stage_path: str) -> tuple[str, ...]:
    """The preprocessor's include roots for a stage: the manifest's folder, then the stage's."""
    return tuple(dict.fromkeys((os.path.realpath(root), os.path.dirname(os.path.realpath(stage_path)))))


def programs_reaching(graph: IncludeGraph, manifest, path: str) -> list[tuple[str, str, list[IncludeSite]]]:
    """(program, stage, include chain) for every program whose stage files include ``path``
    (transitively, on any branch); the chain is empty when ``path`` is the stage file itself."""
    path = graph.loader.canonical(path)
    out = []
    for name, program in manifest.programs.items():
        for stage in program.stages:
            stage_path = graph.loader.canonical(manifest.stage_path(program, stage))
            closure = graph.closure(stage_path, stage_roots(manifest, manifest.root, stage_path))
            if path in closure:
                out.append((name, stage, graph.chain(closure, path)))
    return out
