"""The language server's navigation look-ups: references and hovers, computed in the server's
navigation thread on its own scans of the editor's buffers (an ``OverlayLoader`` over the disk),
so they never wait behind a compile."""

from __future__ import annotations

import os

from lsprotocol import types

from ..errors import ShaderkitError
from ..preprocess import Preprocessor
from ..source import SourceCache
from ..variant_sets import ManifestSites
from . import branches
from . import navigation as nav
from .graph import IncludeGraph, programs_reaching
from .overlay import OverlayLoader


class Lookups:
    """References and hovers; ``uri_of`` names a path the way the client does."""

    def __init__(self, uri_of):
        self.uri_of = uri_of
        self.loader = OverlayLoader()
        self.cache = SourceCache(self.loader)

    def _sync(self, buffers: dict) -> None:
        self.loader.set_buffers(buffers)
        self.cache.resolutions.clear()

    def _rel(self, path: str, roots) -> str:
        return nav._rel(path, roots)

    def references(self, path: str, line: int, buffers: dict, manifest, mtext: str, roots) -> list:
        """Every ``#include`` of the file that ``line`` includes (on an ``#include`` line) or of
        ``path`` itself (anywhere else), then the manifest lines of the programs that reach it."""
        self._sync(buffers)
        graph = IncludeGraph(self.cache, roots)
        site = graph.site_at(path, line)
        target = site.target if site is not None else path
        if target is None:
            return []
        out = [types.Location(self.uri_of(s.path), types.Range(types.Position(s.line, s.start),
                                                                types.Position(s.line, s.end)))
               for s in graph.includers(target, buffers)]
        if manifest is not None:
            sites = ManifestSites(manifest.path, mtext)
            lines = mtext.splitlines()
            seen = set()
            for name, stage, chain in programs_reaching(graph, manifest, target):
                if name in seen:
                    continue
                seen.add(name)
                # a stage file: the line naming it; an included file: the program's table
                where = sites.key(("programs", name), stage) if not chain else sites.table(("programs", name))
                n = max((where.line or 1) - 1, 0)
                width = len(lines[n]) if n < len(lines) else 0
                out.append(types.Location(self.uri_of(os.path.realpath(manifest.path)),
                                          types.Range(types.Position(n, 0), types.Position(n, width))))
        return out

    def hover(self, path: str, line: int, character: int, buffers: dict, manifest, roots) -> str | None:
        """On an ``#include`` line: who includes the file and which programs reach it; on a
        conditional's line: the branch per variant set; on a word: the macro or axis."""
        def rel(p):
            return self._rel(p, roots)

        self._sync(buffers)
        graph = IncludeGraph(self.cache, roots)
        site = graph.site_at(path, line)
        if site is not None:
            return self._include_hover(graph, site, buffers, manifest, rel)
        parts = []
        try:
            scan = self.cache.get(path)
        except ShaderkitError:
            scan = None
        group = branches.group_at(scan, line) if scan is not None else None
        if group is not None and manifest is not None:
            oracle = branches.BranchOracle(Preprocessor([manifest.root], cache=self.cache), manifest)
            reach = programs_reaching(graph, manifest, path)
            stages: dict[str, int] = {}
            for name, _, _ in reach:
                stages[name] = stages.get(name, 0) + 1
            decisions = []
            for name, stage, _ in reach:
                program = manifest.programs[name]
                for target in manifest.targets:
                    d = oracle.decide(program, manifest.stage_path(program, stage), target, group)
                    if stages[name] > 1:
                        d.program = f"{name} ({stage})"
                    decisions.append(d)
            parts.append(branches.hover(group, decisions, manifest.scenes, rel))
        text = self.loader.text(path)
        word = nav.word_at(text, line, character) if text is not None else None
        if word is not None:
            body = nav.hover_text(word, path, self.loader.text, roots, manifest)
            if body is not None:
                parts.append(body)
        return "\n\n---\n\n".join(parts) if parts else None

    def _include_hover(self, graph, site, buffers: dict, manifest, rel) -> str:
        quote = ('"', '"') if site.quoted else ("<", ">")
        head = f"**`#include {quote[0]}{site.name}{quote[1]}`**"
        if site.target is None:
            return head + ": resolves to no file (the including file's folder for quoted names, then the roots)"
        parts = [f"{head} \u2192 `{rel(site.target)}`"]
        includers = graph.includers(site.target, buffers)
        rows = [f"- {rel(s.path)}:{s.line + 1}" for s in includers[:12]]
        if len(includers) > 12:
            rows.append(f"- ... and {len(includers) - 12} more (find references lists them all)")
        parts.append(f"Included by {len(includers)} `#include` line{'s' if len(includers) != 1 else ''}:\n"
                     + "\n".join(rows))
        if manifest is not None:
            reach = programs_reaching(graph, manifest, site.target)
            if reach:
                rows = [f"- **{name}** ({stage}): " + " \u2192 ".join(
                    [f"{rel(s.path)}:{s.line + 1}" for s in chain] + [rel(site.target)])
                        for name, stage, chain in reach]
                count = len(dict.fromkeys(n for n, _, _ in reach))
                parts.append(f"Reached by {count} program{'s' if count != 1 else ''} (on some branch; hover an `#if` line for "
                             "the variants that take it):\n" + "\n".join(rows))
            else:
                parts.append("No program of programs.toml includes it.")
        return "\n\n".join(parts)
