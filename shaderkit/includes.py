"""Includes of the walk: resolution against the roots, include-once, cycles, limits, memo."""

from __future__ import annotations

import hashlib
import os

from . import memo
from .errors import (
    IncludeCycleError,
    IncludeEscapeError,
    IncludeNotFoundError,
    LimitExceededError,
    PreprocessError,
    Site,
)
from .expr import Macro
from .paths import display_path
from .source import FileScan


class IncludesMixin:
    """The ``_Walk`` methods for #include."""

    def _include(self, scan: FileScan, instance: int, d, site: Site) -> None:
        spec = d.rest.strip()
        if len(spec) >= 2 and ((spec[0] == '"' and spec[-1] == '"') or (spec[0] == "<" and spec[-1] == ">")):
            name, quoted = spec[1:-1], spec[0] == '"'
        elif spec[:1] in ('"', "<"):
            close = spec.find('"' if spec[0] == '"' else ">", 1)
            if close > 0:  # as glslang says it (a comment into the next line joins that line in)
                raise PreprocessError(f"extra content after the file name in #include {spec[:close + 1]}: "
                                      f"{spec[close + 1:].strip()!r}", site, self._chain())
            raise PreprocessError(f"unterminated file name in #include {spec}", site, self._chain())
        else:
            raise PreprocessError(f'#include expects "file" or <file>, got {spec or "nothing"!r}',
                                  site, self._chain())
        if not name:
            raise PreprocessError("#include with an empty file name", site, self._chain())
        if "\\" in name:  # a Windows separator, as glslang's includer accepts it
            name = name.replace("\\", "/")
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
