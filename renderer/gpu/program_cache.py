"""Compiled programs keyed by program hash, behind stable handles, swapped at frame boundaries.

::

    get(program, axis values) --VariantResolver--> VariantKey -> VariantBuild (units, program_hash)
        --first use of that hash: link (driver time, kept apart)--> moderngl.Program, UBO bindings
        --> ProgramHandle (one per key; keys whose texts coincide share one Program)

    apply_revision(builds) / reload(units_by_hash, key_hashes) / reload_from_disk(paths)
        --> staged (any thread) --swap() at the frame boundary (GL thread)--> handles repointed;
        a build that fails keeps the last good program and reports the mapped error once
    adopt_manifest(manifest) (GL thread, between frames): every key in use re-keyed, all or
        nothing (``manifest_adoption``)

GLSL 330 / ES 3.00 cannot declare a block's binding, and relinking resets it, so every new
Program gets ``block.binding`` for each std140 block it uses, and its size is checked against
the std140 layout the meta-compiler generated.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Iterable, Mapping

from shaderkit.compilers import MesaCompiler, link_program
from shaderkit.diagnostics import format_text
from shaderkit.errors import ShaderSourceError
from shaderkit.programs import Manifest, load_manifest
from shaderkit.renderer.scene.ubo_blocks import TERRAIN_BLOCKS
from shaderkit.variants import VariantBuild, VariantKey, VariantResolver, program_hash

LOG = logging.getLogger("shaderkit.renderer")


class ProgramBuildError(ShaderSourceError):
    """A variant that never compiled: there is no last good program to keep."""

    def __init__(self, key: VariantKey, text: str):
        super().__init__(f"{key}: program failed to build\n{text}".rstrip())
        self.key = key
        self.text = text

    def __str__(self) -> str:
        return self.message


@dataclass
class CompiledProgram:
    program_hash: str
    program: object                 # moderngl.Program
    units: dict
    link_seconds: float             # driver: compile + link
    first_draw_seconds: float | None = None   # driver: the JIT at the first draw (llvmpipe)
    revision: object = None


@dataclass
class CacheStats:
    compiles: int = 0               # programs linked (driver calls that succeeded)
    failures: int = 0               # builds that failed (preprocess, compile or link)
    hits: int = 0                   # get() answered from the handle table
    shared: int = 0                 # new keys whose program hash was already compiled
    link_seconds: float = 0.0
    first_draw_seconds: float = 0.0
    swaps: int = 0                  # handles repointed by reloads

    def as_json(self) -> dict:
        return dict(self.__dict__)


@dataclass
class ReloadReport:
    revision: object = None
    swapped: list = field(default_factory=list)     # keys now on a new program
    compiled: int = 0
    failed: dict = field(default_factory=dict)      # key -> mapped error text
    unchanged: int = 0

    @property
    def ok(self) -> bool:
        return not self.failed


class ProgramHandle:
    """What passes hold: the program underneath changes on reload, the handle does not."""

    def __init__(self, cache: "ProgramCache", key: VariantKey, compiled: CompiledProgram):
        self._cache = cache
        self.key = key
        self._compiled = compiled
        self.generation = 0          # bumped on every swap (VAOs are per program)
        self.error: str | None = None  # mapped error of the newest revision that failed
        self._vaos: dict = {}

    @property
    def program(self):
        return self._compiled.program

    @property
    def program_hash(self) -> str:
        return self._compiled.program_hash

    @property
    def units(self) -> dict:
        return self._compiled.units

    @property
    def needs_warmup(self) -> bool:
        return self._compiled.first_draw_seconds is None

    def record_first_draw(self, seconds: float) -> None:
        if self._compiled.first_draw_seconds is None:
            self._compiled.first_draw_seconds = seconds
            self._cache.stats.first_draw_seconds += seconds

    def _swap(self, compiled: CompiledProgram) -> None:
        self._compiled = compiled
        self.generation += 1
        for _, vao in self._vaos.values():
            vao.release()
        self._vaos.clear()

    def __getitem__(self, name: str):
        return self.program[name]

    def set(self, **uniforms) -> None:
        """Set uniforms the program has; the driver drops unused ones, so absence is fine."""
        program = self.program
        for name, value in uniforms.items():
            member = program.get(name, None)
            if member is not None:
                member.value = value

    def vertex_array(self, index_buffer=None, index_element_size: int = 4):
        """A VAO without attributes (vertices come from gl_VertexID), cached per program."""
        import moderngl

        slot = id(index_buffer)
        hit = self._vaos.get(slot)
        if hit is not None and hit[0] is index_buffer:
            return hit[1]
        for key, (buffer, vao) in list(self._vaos.items()):  # buffers released by their owner
            if buffer is not None and isinstance(buffer.mglo, moderngl.InvalidObject):
                vao.release()
                del self._vaos[key]
        vao = self._cache.ctx.vertex_array(self.program, [], index_buffer=index_buffer,
                                           index_element_size=index_element_size)
        self._vaos[slot] = (index_buffer, vao)  # the reference keeps id(index_buffer) unique
        return vao

    def __repr__(self) -> str:
        return f"ProgramHandle({self.key}, {self.program_hash[:12]}, generation {self.generation})"


class ProgramCache:
    """Lazily compiled variants of a manifest's programs for one GL context and target."""

    def __init__(self, ctx, manifest: Manifest | str, *, target: str = "gl330",
                 blocks=TERRAIN_BLOCKS, resolver: VariantResolver | None = None,
                 logger: logging.Logger = LOG):
        self.ctx = ctx
        self.manifest = load_manifest(manifest) if isinstance(manifest, str) else manifest
        self.target = target
        self.blocks = tuple(blocks)
        self.resolver = resolver or VariantResolver(self.manifest)
        self.log = logger
        self.stats = CacheStats()
        self.compiled: dict[str, CompiledProgram] = {}     # program hash -> program
        self.handles: dict[VariantKey, ProgramHandle] = {}
        self._fast: dict[tuple, ProgramHandle] = {}        # (program, values) -> handle
        self._adhoc: dict[VariantKey, ProgramHandle] = {}  # not reloaded from the manifest
        self._revision_builds: dict[VariantKey, VariantBuild] = {}
        self._pending: list[tuple[object, list[VariantBuild]]] = []
        self._pending_failures: dict[VariantKey, str] = {}
        self._lock = threading.Lock()
        self._reported: dict[str, int] = {}                # message -> times seen
        self.revision = None

    # -- lookup ----------------------------------------------------------------------------
    def key(self, program: str, values: Mapping[str, int] | None = None) -> VariantKey:
        """Strict: unknown programs, axes and values are ManifestErrors with hints."""
        spec = self.manifest.programs.get(program)
        if spec is None:
            from shaderkit.programs import ManifestError
            raise ManifestError(f"unknown program {program!r} (known: "
                                f"{', '.join(sorted(self.manifest.programs))})", None)
        return self.resolver.key(spec, values)

    def get(self, program: str, values: Mapping[str, int] | None = None) -> ProgramHandle:
        fast = (program, tuple(sorted((values or {}).items())))
        handle = self._fast.get(fast)
        if handle is not None:
            self.stats.hits += 1
            return handle
        key = self.key(program, values)
        handle = self.handles.get(key)
        if handle is None:
            build = self._revision_builds.get(key) or self.resolver.resolve(key, self.target)
            compiled = self.compiled.get(build.program_hash)
            if compiled is None:
                compiled, error = self._link(build)
                if compiled is None:
                    raise ProgramBuildError(key, error)
            else:
                self.stats.shared += 1
            handle = self.handles[key] = ProgramHandle(self, key, compiled)
        else:
            self.stats.hits += 1
        self._fast[fast] = handle
        return handle

    def adhoc(self, name: str, units: Mapping[str, object]) -> ProgramHandle:
        """A program from given units, outside the manifest (benchmarks: the uber shaders)."""
        units = dict(units)
        build = VariantBuild(VariantKey(name, ()), self.target, units, program_hash(units))
        handle = self._adhoc.get(build.key)
        if handle is not None and handle.program_hash == build.program_hash:
            return handle
        compiled = self.compiled.get(build.program_hash)
        if compiled is None:
            compiled, error = self._link(build)
            if compiled is None:
                raise ProgramBuildError(build.key, error)
        handle = self._adhoc[build.key] = ProgramHandle(self, build.key, compiled)
        return handle

    def program_hash(self, program: str, values: Mapping[str, int] | None = None) -> str:
        """The hash a key resolves to now (resolves texts; compiles nothing)."""
        return self.resolver.resolve(self.key(program, values), self.target).program_hash

    # -- compile -----------------------------------------------------------------------------
    def _link(self, build: VariantBuild) -> tuple[CompiledProgram | None, str | None]:
        import moderngl

        start = time.perf_counter()
        try:
            program = link_program(self.ctx, {stage: unit.text for stage, unit in build.units.items()})
        except moderngl.Error as err:
            self.stats.failures += 1
            return None, self._mapped_error(build, str(err))
        seconds = time.perf_counter() - start
        try:
            self._bind_blocks(program)
        except ShaderSourceError as err:
            program.release()
            self.stats.failures += 1
            return None, str(err)
        self.stats.compiles += 1
        self.stats.link_seconds += seconds
        compiled = CompiledProgram(build.program_hash, program, dict(build.units), seconds,
                                   revision=self.revision)
        self.compiled[build.program_hash] = compiled
        return compiled, None

    def _bind_blocks(self, program) -> None:
        import moderngl

        for block in self.blocks:
            member = program.get(block.name, None)
            if not isinstance(member, moderngl.UniformBlock):
                continue
            if member.size != block.size:
                raise ShaderSourceError(f"uniform block {block.name}: the driver reports "
                                        f"{member.size} bytes, the std140 declaration {block.size}")
            member.binding = block.binding

    def _mapped_error(self, build: VariantBuild, raw: str) -> str:
        # Map through shaderkit's Mesa backend: file:line:col with the include chain.
        result = MesaCompiler(self.ctx).compile(build.units)
        text = format_text(result.errors or result.diagnostics)
        return text or raw

    def rebind_blocks(self) -> None:
        """Re-apply the block bindings on every compiled program (cheap; after any relink)."""
        for compiled in self.compiled.values():
            self._bind_blocks(compiled.program)

    # -- reload ------------------------------------------------------------------------------
    def apply_revision(self, builds: Iterable[VariantBuild], revision=None) -> None:
        """Stage new texts (from any thread); ``swap()`` applies them at the next frame boundary."""
        builds = [b for b in builds if b.target == self.target]
        with self._lock:
            self._pending.append((revision, builds))

    def reload(self, new_units_by_hash: Mapping[str, Mapping[str, object]],
               key_hashes: Mapping[VariantKey, str], revision=None, verify: bool = True) -> None:
        """The server client's shape: program hash -> {stage: Unit}, and each key's new hash.
        ``verify``: check that the texts hash to it (not for a matrix revision's texts, whose
        conditionals the driver decides: their blobs were checked against their hashes)."""
        builds = []
        for key, h in key_hashes.items():
            if h not in new_units_by_hash:
                self._report(f"revision {revision}: no texts for {key} (program {h[:12]})")
                continue
            units = dict(new_units_by_hash[h])
            if verify and program_hash(units) != h:  # a torn or corrupt revision: never half-apply it
                self._report(f"revision {revision}: texts of {key} do not hash to {h[:12]}")
                continue
            builds.append(VariantBuild(key, self.target, units, h))
        self.apply_revision(builds, revision)

    def reload_from_disk(self, changed_paths: Iterable[str] | None = None, revision=None) -> None:
        """Re-resolve every key in use from the shader files (all of them when paths is None)."""
        import os

        if changed_paths is None:
            self.resolver = VariantResolver(self.manifest, self.resolver.pp)
        else:
            self.resolver.invalidate_files({os.path.abspath(p) for p in changed_paths})
        builds, failed = [], {}
        for key in list(self.handles):
            try:
                builds.append(self.resolver.resolve(key, self.target))
            except ShaderSourceError as err:  # preprocess errors carry file:line already
                failed[key] = str(err)
        with self._lock:
            self._pending.append((revision, builds))
            self._pending_failures.update(failed)

    def adopt_manifest(self, manifest: Manifest | str):
        """A new manifest: keys in use still valid keep their handles (relinked only where their
        program hash changed), the others are dropped; nothing changes unless all of them build.
        Returns a ``manifest_adoption.AdoptReport``."""
        from .manifest_adoption import adopt_manifest

        return adopt_manifest(self, load_manifest(manifest) if isinstance(manifest, str) else manifest)

    def swap(self) -> ReloadReport:
        """Apply staged revisions (GL thread, between frames).  Never raises for shader errors."""
        with self._lock:
            pending, self._pending = self._pending, []
            failures, self._pending_failures = self._pending_failures, {}
        report = ReloadReport()
        for key, text in failures.items():
            self._fail(report, key, text)
        for revision, builds in pending:
            report.revision = self.revision = revision if revision is not None else self.revision
            for build in builds:
                self._revision_builds[build.key] = build
                handle = self.handles.get(build.key)
                if handle is None:
                    continue  # not in use: a later get() takes this build
                if handle.program_hash == build.program_hash:
                    handle.error = None
                    report.unchanged += 1
                    continue
                compiled = self.compiled.get(build.program_hash)
                if compiled is None:
                    compiled, error = self._link(build)
                    if compiled is None:
                        self._fail(report, build.key, error)
                        continue
                    report.compiled += 1
                handle._swap(compiled)
                handle.error = None
                self.stats.swaps += 1
                report.swapped.append(build.key)
        return report

    def _fail(self, report: ReloadReport, key: VariantKey, text: str) -> None:
        handle = self.handles.get(key)
        if handle is not None:
            handle.error = text
        report.failed[key] = text
        self._report(f"{key}: keeping the last good program\n{text}")

    def _report(self, message: str) -> None:
        """Log a message in full the first time, then only count it (a broken shader retried
        every frame must not flood the log)."""
        seen = self._reported.get(message, 0)
        self._reported[message] = seen + 1
        if seen == 0:
            self.log.error("%s", message.rstrip())

    @property
    def errors(self) -> dict[VariantKey, str]:
        return {k: h.error for k, h in self.handles.items() if h.error}

    def release(self) -> None:
        for handle in [*self.handles.values(), *self._adhoc.values()]:
            handle._swap(handle._compiled)
        for compiled in self.compiled.values():
            compiled.program.release()
        self.compiled.clear()
        self.handles.clear()
        self._adhoc.clear()
        self._fast.clear()
