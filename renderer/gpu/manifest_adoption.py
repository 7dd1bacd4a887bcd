"""A new program manifest adopted by a ``ProgramCache`` at a frame boundary, all or nothing.

::

    adopt_manifest(cache, manifest)            (GL thread, between frames)
      every key in use, re-keyed under the new manifest (its program's axes now, defaults filled)
        program gone, a value gone, a constraint broken  --> dropped (its handle is let go)
        valid --> resolved from disk --> same program hash: kept (no driver call)
                                     --> another hash: the compiled program with that hash,
                                         else linked now
      any key that does not build  --> nothing changes (the report lists the mapped errors)
      else commit: manifest, resolver, handles re-keyed and repointed, lookups cleared

Compiled programs stay keyed by program hash, so texts that did not change are never linked
again, and the programs of dropped keys are still there if a later manifest brings them back.
Staged reloads (``apply_revision`` / ``reload_from_disk``) are for the old manifest's keys: the
texts resolved here are newer, so they are discarded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from shaderkit.errors import ShaderSourceError
from shaderkit.programs import Manifest
from shaderkit.variants import VariantKey, VariantResolver


@dataclass
class AdoptReport:
    kept: list = field(default_factory=list)       # new keys on the program they had
    relinked: list = field(default_factory=list)   # new keys now on another program
    renamed: dict = field(default_factory=dict)    # old key -> new key (the program's axes changed)
    dropped: dict = field(default_factory=dict)    # old key -> why it is no longer a variant
    compiled: int = 0                              # driver links (texts never compiled before)
    failed: dict = field(default_factory=dict)     # new key -> mapped error: nothing was adopted

    @property
    def ok(self) -> bool:
        return not self.failed

    def as_json(self) -> dict:
        return {"kept": [str(k) for k in self.kept], "relinked": [str(k) for k in self.relinked],
                "renamed": {str(a): str(b) for a, b in self.renamed.items()},
                "dropped": {str(k): why for k, why in self.dropped.items()},
                "compiled": self.compiled, "failed": {str(k): t for k, t in self.failed.items()}}


def rekey(resolver: VariantResolver, key: VariantKey) -> VariantKey:
    """``key`` under the resolver's manifest: values of axes its program no longer has are
    left out, new axes take their defaults.  ManifestError where it is no variant any more."""
    program = resolver.manifest.programs.get(key.program)
    if program is None:
        from shaderkit.programs import ManifestError

        raise ManifestError(f"program {key.program} is gone from the manifest", None)
    names = {a.name for a in program.axes}
    return resolver.key(program, {a: v for a, v in key.values if a in names})


def adopt_manifest(cache, manifest: Manifest) -> AdoptReport:
    """Re-resolve ``cache``'s keys in use under ``manifest``; adopt it only if all of them build."""
    same_root = manifest.root == cache.manifest.root
    resolver = VariantResolver(manifest, cache.resolver.pp if same_root else None)
    report = AdoptReport()
    plan = []                                     # (new key, handle, compiled program or None)
    for old, handle in cache.handles.items():
        try:
            new = rekey(resolver, old)
        except ShaderSourceError as err:          # ManifestError: not a variant any more
            report.dropped[old] = err.message
            continue
        if any(new == planned for planned, _, _ in plan):
            report.dropped[old] = f"the same variant as {new} now"
            continue
        if new != old:
            report.renamed[old] = new
        try:
            build = resolver.resolve(new, cache.target)
        except ShaderSourceError as err:          # preprocess errors carry file:line already
            report.failed[new] = str(err)
            continue
        if build.program_hash == handle.program_hash:
            plan.append((new, handle, None))
            continue
        compiled = cache.compiled.get(build.program_hash)
        if compiled is None:
            compiled, error = cache._link(build)
            if compiled is None:
                report.failed[new] = error
                continue
            report.compiled += 1
        plan.append((new, handle, compiled))
    if report.failed:
        for key, text in report.failed.items():
            cache._report(f"manifest {manifest.path} not adopted: {key} does not build\n{text}")
        return report
    _commit(cache, manifest, resolver, plan, report)
    return report


def _commit(cache, manifest, resolver, plan, report: AdoptReport) -> None:
    handles = {}
    for new, handle, compiled in plan:
        handle.key = new
        handle.error = None
        if compiled is None:
            report.kept.append(new)
        else:
            handle._swap(compiled)
            cache.stats.swaps += 1
            report.relinked.append(new)
        handles[new] = handle
    for old in report.dropped:
        handle = cache.handles[old]
        handle._swap(handle._compiled)            # its VAOs released; the program stays cached
    with cache._lock:
        cache._pending.clear()
        cache._pending_failures.clear()
    cache.manifest = manifest
    cache.resolver = resolver
    cache.handles = handles
    cache._fast.clear()
    cache._revision_builds.clear()
