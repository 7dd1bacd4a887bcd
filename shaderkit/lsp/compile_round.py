"""One analysis's compiles: the variants' distinct programs, at most ``cap`` of them chosen
(the defaults, then those that cover most of the edited file), compiled on the real compilers
(the defaults as ``check`` does, the rest the fast way) and added to the analysis as findings.
A program already compiled in this analysis is not compiled again."""

from __future__ import annotations

from ..check import error_diagnostic
from ..compilers import CompilerSet, drop_summaries
from ..errors import CompilerUnavailableError, ShaderSourceError
from ..programs import Manifest
from .findings import Analysis, finding_from_diagnostic


def _variant_label(key, program) -> str:
    defaults = {a.name: a.default for a in program.axes}
    diff = [f"{k}={v}" for k, v in key.values if defaults.get(k) != v]
    return ",".join(diff) or "default"


class CompileRound:
    """The compiles of one analysis, on ``compilers``, against one loaded manifest."""

    def __init__(self, compilers: CompilerSet, manifest: Manifest | None, cap: int, manifest_path: str):
        self.compilers = compilers
        self.manifest = manifest
        self.cap = cap
        self.manifest_path = manifest_path
        self.done: dict = {}      # ident -> (diagnostics, units) already compiled

    def compile(self, programs: dict, out: Analysis, stop=None, focus: str | None = None) -> None:
        """Compile ``programs`` ({program: [(target, key, build or error)]}) into ``out``."""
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
        for ident in [i for i in order if i in self.done]:   # compiled in this analysis already
            self._add(out, ident, self._context(ident, groups)[0], *self.done[ident])
        self._compile_full([i for i in first if i not in self.done], groups, out)
        rest = [i for i in order[len(first):] if i not in self.done]
        if rest and not (stop and stop()):
            self._compile_fast(rest, groups, out, stop)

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

    def _context(self, ident, groups) -> tuple[str, object]:
        name, target, _ = ident
        keys = [k for k, _ in groups[ident]]
        context = f"program {name}, variant {_variant_label(keys[0], self.manifest.programs[name])}, target {target}"
        if len(keys) > 1:
            context += f" (+{len(keys) - 1} more variant{'s' if len(keys) > 2 else ''})"
        return context, groups[ident][0][1]

    def _add(self, out: Analysis, ident, context: str, diags, units) -> None:
        self.done[ident] = (diags, units)
        out.owners[f"program {ident[0]}"] += [finding_from_diagnostic(d, units, context, self.manifest_path)
                                              for d in diags]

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
