"""``check``: preprocess stage files or manifest variants and compile them on the real compilers.

gl330 texts go to Mesa (moderngl, linked with a partner stage when alone) and, as a second
opinion, to glslangValidator; es300 texts go to glslangValidator.  Preprocessing errors are
diagnostics like any other.  Variants are compiled once per unique text, in a process pool
sized to the machine; each error names the variants whose text produced it.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace

from .diagnostics import Diagnostic
from .errors import ShaderSourceError, UsageError
from .preprocess import Preprocessor

STAGE_BY_SUFFIX = {".vert": "vertex", ".frag": "fragment", ".geom": "geometry", ".comp": "compute"}


def find_stage_files(root: str) -> list[str]:
    out = []
    for dirpath, dirnames, files in os.walk(root):
        dirnames.sort()
        out += [os.path.join(dirpath, f) for f in sorted(files) if os.path.splitext(f)[1] in STAGE_BY_SUFFIX]
    return out


def targets_for(target: str | None) -> list[str]:
    return ["gl330", "es300"] if target == "all" else [target or "gl330"]


@dataclass
class CheckReport:
    diagnostics: list[Diagnostic] = field(default_factory=list)
    checked: int = 0            # (text, target) pairs compiled
    skipped: list[str] = field(default_factory=list)

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.severity == "error"]

    def summary(self) -> str:
        warnings = sum(d.severity == "warning" for d in self.diagnostics)
        text = f"checked {self.checked} text(s): {len(self.errors)} error(s), {warnings} warning(s)"
        return text + "".join(f"\n  skipped {s}" for s in self.skipped)


def error_diagnostic(err: ShaderSourceError, what: str = "") -> Diagnostic:
    site = err.site
    return Diagnostic("error", err.message + (f" [{what}]" if what else ""), vendor="shaderkit",
                      path=site.path if site else None, line=site.line if site else None,
                      column=site.column if site else None,
                      included_from=tuple((s.path, s.line) for s in err.included_from))


_SUMMARY = re.compile(r"\d+ compilation errors?\.\s+No code generated\.|'' : compilation terminated"
                      r"|Missing entry point")


def drop_summaries(diags: list[Diagnostic]) -> list[Diagnostic]:
    """glslang's closing lines repeat what the located errors say; keep them only if alone."""
    located = [d for d in diags if d.line is not None and d.severity == "error"
               and not _SUMMARY.search(d.message)]
    return [d for d in diags if not (located and _SUMMARY.search(d.message))]


class _Compilers:
    """Lazily created real compilers (one GL context per process)."""

    def __init__(self):
        self._mesa = self._glslang = None

    def mesa(self):
        if self._mesa is None:
            from .compilers import MesaCompiler
            self._mesa = MesaCompiler()
        return self._mesa

    def glslang(self):
        if self._glslang is None:
            from .compilers import GlslangCompiler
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


def check_files(files, *, include_dirs=(), defines=None, target=None) -> CheckReport:
    report = CheckReport()
    pp = Preprocessor(include_dirs)
    compilers = _Compilers()
    for path in files:
        stage = STAGE_BY_SUFFIX.get(os.path.splitext(path)[1])
        if stage is None:
            raise UsageError(f"{path}: not a stage file (.vert .frag .geom .comp); .glsl files are include-only")
        for t in targets_for(target):
            try:
                unit = pp.preprocess(path, defines=defines, target=t)
            except UsageError as err:
                if target == "all" and "declares" in str(err):
                    report.skipped.append(f"{path} for {t}: {err}")
                    continue
                raise
            except ShaderSourceError as err:
                report.diagnostics.append(error_diagnostic(err, t))
                continue
            report.diagnostics += compilers.compile({stage: unit}, t)
            report.checked += 1
    return report


# -- variants in parallel -------------------------------------------------------------------
def _compile_task(task) -> tuple[str, list[Diagnostic]]:
    """Worker: preprocess the program's stages (own warm cache per process) and compile."""
    ident, root, target, stages = task
    state = _WORKER
    if state.get("root") != root:
        state.update(root=root, pp=Preprocessor([root]), compilers=_Compilers())
    units = {}
    try:
        for stage, (path, defines, decided) in stages.items():
            units[stage] = state["pp"].preprocess(path, defines=defines, decided=decided, target=target)
    except ShaderSourceError as err:
        return ident, [error_diagnostic(err)]
    return ident, state["compilers"].compile(units, target)


_WORKER: dict = {}


def check_variants(manifest_path: str, which="all", targets=None, jobs: int | None = None,
                   progress=None) -> CheckReport:
    from .build import IncrementalBuilder

    builder = IncrementalBuilder(manifest_path, variants=which, targets=targets)
    builds = builder.build()
    by_program: dict[tuple[str, str], list] = {}
    for (key, target), b in builds.items():
        by_program.setdefault((target, b.program_hash), []).append(key)
    tasks = []
    for (target, phash), keys in sorted(by_program.items()):
        b = builds[(keys[0], target)]
        stages = {s: (u.path, dict(u.defines), dict(u.decided)) for s, u in b.units.items()}
        tasks.append((f"{target}:{phash}", builder.manifest.root, target, stages))
    report = CheckReport()
    jobs = jobs or max(1, min(len(tasks), os.cpu_count() or 1))
    show = progress if progress is not None else sys.stderr.isatty()
    results = []
    if jobs == 1:
        results = [_compile_task(t) for t in tasks]
    else:
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_compile_task, t) for t in tasks]
            for done, fut in enumerate(as_completed(futures), 1):
                results.append(fut.result())
                if show:
                    bar = "#" * (30 * done // len(futures))
                    print(f"\rcompiling [{bar:<30}] {done}/{len(futures)}", end="", file=sys.stderr)
        if show:
            print(file=sys.stderr)
    for ident, diags in sorted(results, key=lambda r: r[0]):
        target, phash = ident.split(":")
        names = sorted(str(k) for k in by_program[(target, phash)])
        shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
        report.diagnostics += [replace(d, message=f"{d.message} [{target}: {shown}]") for d in diags]
        report.checked += 1
    return report

