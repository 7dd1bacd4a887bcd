"""Applying a revision: its texts as ``Unit``s, compiled on the caller's GL context, or handed
to the renderer's ``ProgramCache`` at a frame boundary (``HotReload``).

A blob is a flattened text and its origin map (``origins/<hash>.json``, paths relative to the
shader root); ``shaderkit.bundle.unit_from_blob`` rebuilds the ``Unit`` the server built, so its
canonical hash, its program hash and every mapped line equal the server's.
``compile_revision`` compiles through moderngl on the calling thread (GL contexts are
thread-bound) and keeps the raw driver log for ``POST /diagnostics`` beside the locally mapped
diagnostics.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from shaderkit.bundle import unit_from_blob, variant_name
from shaderkit.compilers import MesaCompiler, link_program, version_of, with_partner_stages
from shaderkit.diagnostics import Diagnostic, format_text

__all__ = ["CompiledVariant", "HotReload", "compile_revision", "unit_from_blob"]


@dataclass
class CompiledVariant:
    program: str
    variant: str                       # "A=1,B=0" as in the manifest
    target: str
    ok: bool
    log: str                           # the driver's text (moderngl's error), "" when clean
    diagnostics: list[Diagnostic] = field(default_factory=list)   # mapped to file:line:col
    program_object: object = None      # moderngl.Program when ``keep=True`` and ok
    seconds: float = 0.0

    def mapped_text(self) -> str:
        return format_text(self.diagnostics).rstrip() or self.log.strip()


def compile_revision(revision, ctx, target: str = "gl330", *, keep: bool = False,
                     only: set | None = None) -> list[CompiledVariant]:
    """Compile every (program, variant) of ``revision`` at ``target`` on ``ctx`` (this thread).

    ``only``: a set of (program, variant) to restrict to. Programs with equal hashes are
    compiled once. ``keep``: return the moderngl programs (the caller releases them).
    """
    import moderngl

    done: dict[str, CompiledVariant] = {}
    out = []
    for program, variant, entry in revision.variants(target, only):
        hit = done.get(entry["program"])
        if hit is None:
            units = revision.entry_units(entry)
            texts = with_partner_stages({s: u.text for s, u in units.items()},
                                        *version_of(next(iter(units.values()))))
            start = time.perf_counter()
            try:
                prog = link_program(ctx, texts)
                log, diags = "", []
            except moderngl.Error as err:
                prog, log = None, str(err)
                diags = MesaCompiler(ctx).compile(units).diagnostics
            seconds = time.perf_counter() - start
            if prog is not None and not keep:
                prog.release()
                prog = None
            hit = done[entry["program"]] = CompiledVariant(program, variant, target, not log, log,
                                                           diags, prog, seconds)
            out.append(hit)
        else:
            out.append(CompiledVariant(program, variant, target, hit.ok, hit.log, hit.diagnostics,
                                       hit.program_object, 0.0))
    return out


class HotReload:
    """Glue for the renderer: at a frame boundary, the newest revision goes to the ProgramCache.

    Call ``frame_boundary()`` from the GL thread before drawing. Handles keep their last good
    program when a revision fails; the failure is logged once and posted with the raw driver log
    (compiled again here, so the server maps exactly what the driver said).
    """

    def __init__(self, client, cache):
        self.client = client
        self.cache = cache
        self.revision = None         # the last Revision applied

    def frame_boundary(self):
        """The cache's ReloadReport when a revision was applied, else None (no waiting)."""
        rev = self.client.poll_ready()
        if rev is None:
            return None
        cache = self.cache
        # a matrix revision lists every variant of the full matrix: make only those in use
        by_hash, keys = rev.reload_args(cache.target, list(cache.handles) if rev.is_matrix else None)
        cache.reload(by_hash, keys, revision=rev.number, verify=not rev.is_matrix)
        report = cache.swap()
        self.revision = rev
        named = {(k.program, variant_name(k)): k for k in keys}
        results = []
        for program, variant, _ in rev.variants(cache.target, set(named) if rev.is_matrix else None):
            key = named.get((program, variant))
            if key in report.failed:        # again, for the raw log the server maps itself
                results += compile_revision(rev, cache.ctx, cache.target, only={(program, variant)})
            elif key in report.swapped:
                results.append(CompiledVariant(program, variant, cache.target, True, "", []))
        self.client.report(rev, results, ctx=cache.ctx, log=False)   # the cache logs, once
        return report
