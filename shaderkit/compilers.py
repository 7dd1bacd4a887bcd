"""Real compilers: Mesa through a headless moderngl context, and glslangValidator.

Both turn ``{stage: Unit}`` into a ``CompileResult`` whose diagnostics point into the
original files.  A lone stage gets a generated minimal partner so the driver links, and
whatever the partner provokes is reported at program level, never in the user's file.
This is the only shaderkit module that talks to a GPU driver.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field, replace

from .diagnostics import Diagnostic, parse_log, remap
from .errors import CompilerUnavailableError, UsageError
from .unit import declared_version

STAGES = ("vertex", "fragment", "geometry", "compute")
EXTENSIONS = {"vertex": "vert", "fragment": "frag", "geometry": "geom", "compute": "comp"}
_MODERNGL_ORDER = ("vertex", "fragment", "geometry")   # order moderngl compiles (and stops) in
_SECTION = re.compile(r"^(\w+)_shader\n=+\n", re.M)


@dataclass
class CompileResult:
    ok: bool
    diagnostics: list[Diagnostic] = field(default_factory=list)
    seconds: float = 0.0          # time spent inside the driver / tool

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.severity == "error"]

    @property
    def warnings(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.severity == "warning"]


def _check_stages(units: dict) -> None:
    if not units:
        raise UsageError("nothing to compile: no stages given")
    unknown = set(units) - set(STAGES)
    if unknown:
        raise UsageError(f"unknown shader stage(s) {sorted(unknown)} (use {', '.join(STAGES)})")


def version_of(unit) -> tuple[int, bool]:
    """What the driver will see: the text's own #version first, then the unit's fields."""
    return declared_version(unit.text) or (unit.version or (100 if unit.es else 110), bool(unit.es))


def partner_source(stage: str, version: int, es: bool) -> str:
    """A do-nothing shader of ``stage`` for the same #version and profile."""
    head = f"#version {version}{' es' if es and version >= 300 else ''}\n"
    if stage == "vertex":
        return head + "void main() { gl_Position = vec4(0.0); }\n"
    if stage != "fragment":
        raise UsageError(f"no generated partner for stage {stage!r}")
    precision = "precision mediump float;\n" if es else ""
    if (es and version >= 300) or (not es and version >= 130):
        return head + precision + "out vec4 shaderkit_color;\nvoid main() { shaderkit_color = vec4(0.0); }\n"
    return head + precision + "void main() { gl_FragColor = vec4(0.0); }\n"


# -- link errors: point at the declarations they name --------------------------------------
_DECL_QUALIFIERS = (r"(?:layout\s*\([^)]*\)\s*)?(?:(?:flat|smooth|noperspective|centroid|invariant|"
                    r"highp|mediump|lowp|uniform|in|out|varying|attribute|buffer)\s+)+")


def _link_names(message: str) -> list[str]:
    names = re.findall(r"`(\w+)'", message)
    names += [m.split()[-1] for m in re.findall(r'"([^"]*\w)"', message)]   # glslang: " vec3 v"
    return [n for n in dict.fromkeys(names) if n != "main"]


def attribute_link_errors(diags: list[Diagnostic], units: dict) -> list[Diagnostic]:
    """Program-level link entries naming a variable -> at its declaration (consumer stage
    first), with a note at the producer's declaration."""
    order = [s for s in ("compute", "geometry", "fragment", "vertex") if s in units]
    out = []
    for d in diags:
        if d.output_line is not None or d.severity != "error":
            out.append(d)
            continue
        mentioned = [s for s in order if re.search(rf"\b{s}\b", d.message, re.I)] or order
        found = []
        for name in _link_names(d.message):
            decl = re.compile(rf"^\s*{_DECL_QUALIFIERS}\w+\s+{name}\s*[;\[]", re.M)
            for stage in mentioned:
                lines = units[stage].lines
                hit = next((k for k, text in enumerate(lines, 1) if decl.match(text)), None)
                if hit is not None:
                    found.append((stage, hit, re.search(rf"\b{name}\b", lines[hit - 1]).start() + 1))
            if found:
                break
        if not found:
            out.append(d)
            continue
        stage, line, col = found[0]
        out.extend(remap([replace(d, output_line=line, output_column=col, stage=stage, vendor=None)],
                         units[stage], output_lines=True))
        for stage, line, col in found[1:]:
            note = Diagnostic("note", f"{stage} shader declaration", line, col, stage=stage, raw=d.raw)
            out.extend(remap([note], units[stage], output_lines=True))
    return out


# -- Mesa through moderngl ---------------------------------------------------------------------
def _driver_text(text: str) -> str:
    """moderngl strips sources: keep leading blank lines so line numbers stay right."""
    stripped = text.lstrip()
    if stripped != text and "\n" in text[: len(text) - len(stripped)]:
        return "//" + text
    return text


class _KeepIncludes:
    """moderngl expands ``#include "x"`` textually, even in comments: leave them as they are."""

    def __init__(self, ctx, texts):
        self.includes = ctx.includes
        self.saved = {}
        for m in re.finditer(r'#include\s+"([^"]+)"', "\n".join(texts)):
            name = m[1]
            if name not in self.saved:
                self.saved[name] = self.includes.get(name)
                self.includes[name] = m[0]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for name, old in self.saved.items():
            if old is None:
                self.includes.pop(name, None)
            else:
                self.includes[name] = old


def link_program(ctx, sources: dict):
    """A moderngl program (or compute shader) from flattened stage texts; raises moderngl.Error.

    The one place the project hands texts to moderngl: it keeps line numbers and leaves
    ``#include`` text alone (see ``_driver_text`` and ``_KeepIncludes``).
    """
    texts = {s: _driver_text(t) for s, t in sources.items()}
    with _KeepIncludes(ctx, texts.values()):
        if "compute" in texts:
            return ctx.compute_shader(texts["compute"])
        return ctx.program(vertex_shader=texts.get("vertex"), fragment_shader=texts.get("fragment"),
                           geometry_shader=texts.get("geometry"))


def with_partner_stages(texts: dict, version: int, es: bool) -> dict:
    """A lone vertex or fragment text completed by a minimal partner, for linking."""
    texts = dict(texts)
    if "compute" not in texts:
        for stage in ("vertex", "fragment"):
            texts.setdefault(stage, partner_source(stage, version, es))
    return texts


class MesaCompiler:
    """Compiles and links through the one headless context (created on first use, then reused)."""

    def __init__(self, ctx=None, require: int = 330):
        self._ctx = ctx
        self._require = require

    @property
    def ctx(self):
        if self._ctx is None:
            from .gl import create_context
            self._ctx = create_context(self._require)
        return self._ctx

    def compile(self, units: dict) -> CompileResult:
        _check_stages(units)
        results = []
        if "compute" in units:
            results.append(self._graphics({"compute": units["compute"]}))
        graphics = {s: u for s, u in units.items() if s != "compute"}
        if graphics:
            results.append(self._graphics(graphics))
        return CompileResult(all(r.ok for r in results),
                             [d for r in results for d in r.diagnostics],
                             sum(r.seconds for r in results))

    def _build(self, sources: dict) -> tuple[str | None, float]:
        import moderngl

        start = time.perf_counter()
        try:
            prog = link_program(self.ctx, sources)
        except moderngl.Error as err:
            return str(err), time.perf_counter() - start
        seconds = time.perf_counter() - start
        prog.release()
        return None, seconds

    def _graphics(self, units: dict) -> CompileResult:
        sources = with_partner_stages({s: u.text for s, u in units.items()},
                                      *version_of(next(iter(units.values()))))
        error, seconds = self._build(sources)
        if error is None:
            return CompileResult(True, [], seconds)
        lone = set(sources) != set(units)
        diags, failed = self._split(error, units)
        if failed is None:  # a link error: every stage compiled
            if not lone:
                diags = attribute_link_errors(diags, units)
            return CompileResult(False, diags, seconds)
        # moderngl stops at the first failing stage: check the later user stages on their own
        later = _MODERNGL_ORDER[_MODERNGL_ORDER.index(failed) + 1:] if failed in _MODERNGL_ORDER else ()
        for stage in later:
            if stage in units and len(units) > 1:
                sub = self._graphics({stage: units[stage]})
                seconds += sub.seconds
                diags += [d for d in sub.diagnostics if d.stage == stage]
        return CompileResult(False, diags, seconds)

    @staticmethod
    def _split(error: str, units: dict) -> tuple[list[Diagnostic], str | None]:
        """(diagnostics, the stage that failed to compile or None for a link failure)."""
        head, _, body = error.partition("\n\n")
        if head.startswith("GLSL Linker failed"):
            body = re.sub(r"^\w+\n=+\n", "", body.lstrip("\n"))
            return parse_log(body, vendor="mesa"), None
        parts = _SECTION.split(body)
        if len(parts) < 3:
            return [Diagnostic("error", error.strip(), raw=error, vendor="mesa")], None
        diags, failed = [], None
        for k in range(1, len(parts) - 1, 2):
            stage, log = parts[k], parts[k + 1]
            failed = failed or stage
            entries = [replace(d, stage=stage) for d in parse_log(log, vendor="mesa")]
            if stage in units:
                diags += remap(entries, units[stage])
            else:  # the generated partner: never in the user's file
                diags += [replace(d, output_line=None, output_column=None,
                                  message=f"generated {stage} stage: {d.message}") for d in entries]
        return diags, failed


# -- glslangValidator ---------------------------------------------------------------------------
class GlslangCompiler:
    """Runs ``glslangValidator`` once per call, for one program or a batch of units."""

    def __init__(self, executable: str | None = None, timeout: float = 30.0):
        self.executable = executable or shutil.which("glslangValidator")
        if self.executable is None:
            raise CompilerUnavailableError(
                "glslangValidator not found on PATH (install it: apt-get install glslang-tools)")
        self.timeout = timeout

    def compile(self, units: dict, link: bool = True) -> CompileResult:
        """One program, linked (``-l``): also a lone stage, so a missing ``main`` is reported."""
        _check_stages(units)
        items = list(units.items())
        do_link = link
        results, tail, seconds = self._run(items, ["-l"] if do_link else [])
        diags = [d for r in results for d in r]
        if do_link:
            diags += attribute_link_errors(tail, units)
        else:
            diags += tail
        ok = not any(d.severity == "error" for d in diags)
        return CompileResult(ok, diags, seconds)

    def compile_many(self, items) -> list[CompileResult]:
        """Unlinked check of many ``(stage, unit)`` pairs in a single process."""
        items = list(items)
        for stage, _ in items:
            _check_stages({stage: None})
        if not items:
            return []
        results, tail, seconds = self._run(items, [])
        share = seconds / len(items)
        out = [CompileResult(not any(d.severity == "error" for d in r), r, share) for r in results]
        if tail:  # location-less lines outside any section: give them to the first unit
            out[0].diagnostics.extend(tail)
            out[0].ok = out[0].ok and not any(d.severity == "error" for d in tail)
        return out

    def _run(self, items, flags) -> tuple[list[list[Diagnostic]], list[Diagnostic], float]:
        with tempfile.TemporaryDirectory(prefix="shaderkit-glslang-") as tmp:
            names = []
            for k, (stage, unit) in enumerate(items):
                name = f"u{k}.{EXTENSIONS[stage]}"
                with open(os.path.join(tmp, name), "w", encoding="utf-8", newline="\n") as f:
                    f.write(unit.text)
                names.append(name)
            start = time.perf_counter()
            try:
                proc = subprocess.run([self.executable, *flags, *names], cwd=tmp, capture_output=True,
                                      text=True, timeout=self.timeout)
            except subprocess.TimeoutExpired:
                seconds = time.perf_counter() - start
                diag = Diagnostic("error", f"glslangValidator timed out after {self.timeout:g} s",
                                  vendor="glslang")
                return [[] for _ in items], [diag], seconds
            seconds = time.perf_counter() - start
        sections: dict[str, list[str]] = {n: [] for n in names}
        tail: list[str] = []
        current = None if len(names) > 1 else names[0]
        for line in (proc.stdout + proc.stderr).split("\n"):
            if line.strip() in sections:
                current = line.strip()
                continue
            if re.match(r"(ERROR|WARNING): Link", line):
                current = None
            (sections[current] if current else tail).append(line)
        per_unit = []
        for name, (stage, unit) in zip(names, items):
            entries = [replace(d, stage=stage, reported_file=None if d.reported_file == name
                               else d.reported_file) for d in parse_log("\n".join(sections[name]),
                                                                        vendor="glslang")]
            located = [d for d in entries if d.output_line is not None and d.reported_file is None]
            per_unit.append(remap(located, unit) + [d for d in entries if d not in located])
        tail_diags = parse_log("\n".join(tail), vendor="glslang")
        if proc.returncode not in (0, 1, 2, 3) and not any(per_unit) and not tail_diags:
            tail_diags.append(Diagnostic("error", f"glslangValidator exited with {proc.returncode}",
                                         vendor="glslang"))
        return per_unit, tail_diags, seconds


def compile_units(units: dict, backend: str = "mesa", **options) -> CompileResult:
    """One-shot convenience; for many compiles, keep a compiler object instead."""
    if backend == "mesa":
        return MesaCompiler(**options).compile(units)
    if backend == "glslang":
        return GlslangCompiler(**options).compile(units)
    raise UsageError(f"unknown compiler backend {backend!r} (use 'mesa' or 'glslang')")


_SUMMARY = re.compile(r"\d+ compilation errors?\.\s+No code generated\.|'' : compilation terminated"
                      r"|Missing entry point")


def drop_summaries(diags: list[Diagnostic]) -> list[Diagnostic]:
    """glslang's closing lines repeat what the located errors say; keep them only if alone."""
    located = [d for d in diags if d.line is not None and d.severity == "error"
               and not _SUMMARY.search(d.message)]
    return [d for d in diags if not (located and _SUMMARY.search(d.message))]


class CompilerSet:
    """The real compilers of a check, created on first use (one GL context per process):
    gl330 on Mesa with glslang as a second opinion, es300 on glslang."""

    def __init__(self):
        self._mesa = self._glslang = None

    def mesa(self):
        if self._mesa is None:
            self._mesa = MesaCompiler()
        return self._mesa

    def glslang(self):
        if self._glslang is None:
            self._glslang = GlslangCompiler()
        return self._glslang

    def compile(self, units: dict, target: str) -> list[Diagnostic]:
        if target.startswith("es"):
            return drop_summaries(self.glslang().compile(units).diagnostics)
        diags = self.mesa().compile(units).diagnostics
        if not any(d.severity == "error" for d in diags):
            second = drop_summaries(self.glslang().compile(units).diagnostics)
            diags += [replace(d, severity="warning", message=f"glslang (second opinion): {d.message}")
                      for d in second if d.severity == "error"]
        return diags
