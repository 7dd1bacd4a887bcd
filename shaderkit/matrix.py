"""Whole variant matrices without a preprocess per text: program identities from residuals.

::

    stage file x target --one preprocess, its axes unknown--> Residual (residual.py)
    key --each stage's Residual.text_id (memoised walk)--> canonical hashes --> program hash

The program hash is ``variants.program_hash`` of the texts preprocessing with the key's
values would give, so a key here and ``VariantResolver.resolve`` agree on it; a stage whose
residual cannot be evaluated by itself (``Undecidable``, or an error only the undecided
branches raise) falls back to the resolver, key by key.  ``analyse_matrix`` is the ``variants``
report: counts over the full matrix (constraints applied) and over the reachable keys.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

from .errors import ShaderkitError
from .programs import Program
from .residual import Residual, Undecidable
from .variants import VariantKey, VariantResolver


@dataclass
class StageResidual:
    """A stage's residual at one target: ``residual`` None when its keys go one by one."""

    unit: object                  # the residual Unit (None if even that failed)
    residual: Residual | None
    reason: str = ""              # why there is no evaluator
    error: Exception | None = None   # what the residual's preprocess raised (unit None)


class Matrix:
    """Program hashes of many keys, one preprocess per (stage file, target, axes it sees)."""

    def __init__(self, resolver: VariantResolver):
        self.resolver = resolver
        self.manifest = resolver.manifest
        self.pp = resolver.pp
        self.stages: dict[tuple, StageResidual] = {}      # (path, target, program axes) -> residual
        self._by_seen: dict[tuple, StageResidual] = {}    # (path, target, seen axes) -> residual
        self.fallbacks = 0                                # keys resolved by the resolver
        self._previous: dict[tuple, Residual] = {}        # before a code-only edit: see invalidate
        self.adopted = 0                                  # residuals that kept their keys' texts
        self._keys: dict[str, tuple] = {}                 # program -> (axes, its full matrix)
        self._codes: dict[str, tuple] = {}                # program -> (keys, their codes)

    def keys(self, program: Program) -> list[dict]:
        """The full matrix of ``program`` (constraints applied), kept: a Matrix serves one
        manifest (a changed manifest needs a new Matrix)."""
        axes = tuple((a.name, tuple(a.values), a.default) for a in program.axes)
        hit = self._keys.get(program.name)
        if hit is None or hit[0] != axes:
            hit = self._keys[program.name] = (axes, matrix_keys(self.resolver, program))
        return hit[1]

    def codes(self, program: Program, order, axes, keys=None) -> list[str]:
        """The matrix bundle's variant codes of ``keys`` (default ``keys(program)``), kept
        while the same list is asked for."""
        from .bundle import variant_code

        keys = self.keys(program) if keys is None else keys
        hit = self._codes.get(program.name)
        if hit is None or hit[0] is not keys:
            hit = self._codes[program.name] = (keys, [variant_code(order, axes, v) for v in keys])
        return hit[1]

    def invalidate(self, paths: set[str]) -> None:
        """Forget the residuals that read ``paths`` (or looked one up and missed it).  The
        residual made next adopts the old one's per-key texts where the edit leaves every
        walk alike (``Residual.adopt``: code-only edits, a #define nothing tests) instead of
        walking every key again.  The caller has invalidated the preprocessor's sources; the
        key lists stay (the manifest decides them)."""
        if not paths:
            return
        for table in (self.stages, self._by_seen):
            for key, part in list(table.items()):
                unit = part.unit
                deps = None if unit is None else unit.files.keys() | set(unit.probes)
                if deps is None or not paths.isdisjoint(deps):
                    del table[key]
                    if table is self._by_seen and part.residual is not None:
                        self._previous[key] = part.residual

    def stage(self, program: Program, stage: str, target: str) -> StageResidual:
        path = self.manifest.stage_path(program, stage)
        names = tuple(sorted(a.name for a in program.axes if a.applies_to(target)))
        key = (path, target, names)
        hit = self.stages.get(key)
        if hit is None:
            hit = self.stages[key] = self._residual(program, path, target, names)
        return hit

    def _residual(self, program: Program, path: str, target: str, names: tuple) -> StageResidual:
        defaults = {a.name: a.default for a in program.axes}
        sizes = {a.name: len(a.values) for a in program.axes}
        try:
            unit = self.pp.preprocess(path, target=target, unknown=names,
                                      defines={n: defaults[n] for n in names})
        except ShaderkitError as err:    # e.g. GLSL ES: an undefined name under an undecided #if
            return StageResidual(None, None, str(err), err)
        seen = tuple(n for n in names if n in unit.used_identifiers)
        hit = self._by_seen.get((path, target, seen))
        if hit is not None:
            return hit
        if seen != names:   # the same text without define lines for the axes it does not mention:
            # each condition that reads one was decided without it, so any value decides it alike
            unit = self.pp.preprocess(path, target=target, unknown=seen,
                                      defines={n: defaults[n] for n in seen},
                                      decided={n: defaults[n] for n in names if n not in seen})
        try:
            made = StageResidual(unit, Residual(unit, seen, sizes))
        except (Undecidable, ShaderkitError) as err:
            made = StageResidual(unit, None, str(err))
        previous = self._previous.pop((path, target, seen), None)
        if previous is not None and made.residual is not None and made.residual.adopt(previous):
            self.adopted += 1
        self._by_seen[(path, target, seen)] = made
        return made

    def program_hashes(self, program: Program, target: str, keys: list[dict],
                       texts: set | None = None, tick=None) -> list[str]:
        """The program hash of each key (dicts: axis -> value); ``texts`` collects
        (stage, canonical hash) of every stage text met."""
        stages = sorted(program.stages)
        parts = [self.stage(program, s, target) for s in stages]
        evaluators = [p.residual for p in parts]
        programs: dict[tuple, str] = {}
        out = []
        for n, values in enumerate(keys):
            try:
                ids = tuple(r.text_id(values) if r is not None else self._leaf(program, s, target, values)
                            for s, r in zip(stages, evaluators))
            except Undecidable:   # a condition only the driver can decide: that stage key by key
                for part in parts:
                    if part.residual is not None and part.residual.failed is not None:
                        part.residual, part.reason = None, str(part.residual.failed)
                evaluators = [p.residual for p in parts]
                ids = tuple(r.text_id(values) if r is not None else self._leaf(program, s, target, values)
                            for s, r in zip(stages, evaluators))
            h = programs.get(ids)
            if h is None:
                hashes = [r.canonical_hash(i) if r is not None else i for r, i in zip(evaluators, ids)]
                digest = hashlib.sha256()
                for s, ch in zip(stages, hashes):   # variants.program_hash
                    digest.update(f"{s}:{ch}\n".encode())
                h = programs[ids] = digest.hexdigest()
                if texts is not None:
                    texts.update(zip(stages, hashes))
            out.append(h)
            if tick is not None and n % 512 == 511:
                tick(512)
        if tick is not None:
            tick(len(keys) % 512)
        return out

    def _leaf(self, program: Program, stage: str, target: str, values: dict) -> str:
        self.fallbacks += 1
        key = VariantKey.of(program.name, values)
        return self.resolver.stage_unit(program, stage, target, key).canonical_hash


def matrix_keys(resolver: VariantResolver, program: Program) -> list[dict]:
    """The full matrix (constraints applied), as dicts, in ``VariantKey`` order."""
    return [k.defines for k in resolver.all_keys(program)]


@dataclass
class MatrixReport:
    requested: int
    unique: int
    unique_texts: int
    effective: list[str]
    dead: list[str]
    per_target: dict
    reachable: int = 0            # keys the variant sets and toggles reach (--variants used)
    reachable_unique: int = 0     # their distinct programs
    extra: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return {"requested": self.requested, "unique": self.unique, "unique_texts": self.unique_texts,
                "effective": self.effective, "dead": self.dead, "per_target": self.per_target,
                "reachable": self.reachable, "reachable_unique": self.reachable_unique}


def matrix_size(resolver: VariantResolver, program: Program, targets) -> int:
    """Keys the report evaluates for ``program`` (full matrix and reachable, every target)."""
    scenes = resolver.manifest.scenes
    return len(targets) * (scenes.count_valid(list(program.axes)) + len(resolver.reachable_keys(program)))


def analyse_matrix(matrix: Matrix, program: Program, targets=None, tick=None) -> MatrixReport:
    """The ``variants`` report of one program: what ``analyse_program`` and the key-by-key
    definition give (counts, effective and dead axes), plus the reachable keys' figures."""
    resolver = matrix.resolver
    targets = list(targets or resolver.manifest.targets)
    keys = matrix.keys(program)
    reach = [k.defines for k in resolver.reachable_keys(program)]
    names = [a.name for a in program.axes]
    rows = [tuple(v[n] for n in names) for v in keys]
    programs, reach_programs, texts, effective, per_target = set(), set(), set(), set(), {}
    for target in targets:
        hashes = matrix.program_hashes(program, target, keys, texts, tick)
        reached = matrix.program_hashes(program, target, reach, None, tick)
        programs |= {(target, h) for h in hashes}
        reach_programs |= {(target, h) for h in reached}
        per_target[target] = {"requested": len(keys), "unique": len(set(hashes)),
                              "reachable": len(reach), "reachable_unique": len(set(reached))}
        for i, name in enumerate(names):
            if name in effective:
                continue
            others: dict = {}
            for row, h in zip(rows, hashes):
                if others.setdefault(row[:i] + row[i + 1:], h) != h:
                    effective.add(name)
                    break
    return MatrixReport(
        requested=len(keys) * len(targets), unique=len(programs), unique_texts=len(texts),
        effective=[n for n in names if n in effective], dead=[n for n in names if n not in effective],
        per_target=per_target, reachable=len(reach) * len(targets), reachable_unique=len(reach_programs))
