"""Variants: program + one value per axis -> resolved, hashed stage texts; only what differs.

::

    program axes ----unknown pass (every axis UNKNOWN)----> axes each stage can see
    variant key  ----project onto those axes----> memo key -> Unit (preprocessed once)
                                                             -> canonical hash
    program hash = hash of its stages' canonical hashes: equal hashes share one compiled program

A stage is preprocessed once per distinct value of the axes it can see, so an axis that a
stage never tests does not multiply its work, its texts or its cache entries.
"""

from __future__ import annotations

import hashlib
import itertools
import os
from dataclasses import dataclass

from .preprocess import Preprocessor
from .programs import Manifest, ManifestError, Program
from .unit import Unit


@dataclass(frozen=True, order=True)
class VariantKey:
    program: str
    values: tuple[tuple[str, int], ...]   # (axis, value), sorted by axis name

    @classmethod
    def of(cls, program: str, values: dict) -> "VariantKey":
        return cls(program, tuple(sorted((k, int(v)) for k, v in values.items())))

    def __str__(self) -> str:
        return f"{self.program}[{','.join(f'{k}={v}' for k, v in self.values)}]"

    @property
    def defines(self) -> dict[str, int]:
        return dict(self.values)


@dataclass(frozen=True)
class VariantBuild:
    key: VariantKey
    target: str
    units: dict            # stage -> Unit
    program_hash: str      # identity of the compiled program


def program_hash(units: dict) -> str:
    h = hashlib.sha256()
    for stage in sorted(units):
        h.update(f"{stage}:{units[stage].canonical_hash}\n".encode())
    return h.hexdigest()


class VariantResolver:
    """Resolves variants of a manifest's programs; memoises per stage and visible axes."""

    def __init__(self, manifest: Manifest, preprocessor: Preprocessor | None = None):
        self.manifest = manifest
        self.pp = preprocessor or Preprocessor([manifest.root])
        self.visible: dict[tuple, tuple[str, ...]] = {}   # (program, stage, target) -> axes
        self.visible_deps: dict[tuple, frozenset[str]] = {}  # files and probes of that pass
        self.units: dict[tuple, Unit] = {}                # (program, stage, target, projection)
        self.by_file: dict[str, set] = {}                 # file or probe -> unit memo keys
        self.dropped: list[Unit] = []                     # units the last invalidation removed
        self.log: list[str] = []                          # every preprocess run, in order

    # -- keys ----------------------------------------------------------------------------
    def key(self, program: Program, values: dict | None = None) -> VariantKey:
        values = dict(values or {})
        self.manifest.check_defines(values, program)
        full = {a.name: a.default for a in program.axes}
        full.update({k: int(str(v), 0) for k, v in values.items()})
        return VariantKey.of(program.name, full)

    def all_keys(self, program: Program) -> list[VariantKey]:
        names = [a.name for a in program.axes]
        return [VariantKey.of(program.name, dict(zip(names, combo)))
                for combo in itertools.product(*(a.values for a in program.axes))]

    # -- resolution ----------------------------------------------------------------------
    # Memo keys name the stage FILE, not the program: a text depends only on the file, the
    # target and the values of the axes it sees, so programs sharing a stage share its texts
    # and a manifest edit keeps every text whose inputs did not change.
    def visible_axes(self, program: Program, stage: str, target: str) -> tuple[str, ...]:
        """Axes the stage's text can depend on: found by a pass with every axis unknown."""
        path = self.manifest.stage_path(program, stage)
        axes = [a for a in program.axes if a.applies_to(target)]
        memo = (path, target, tuple(a.name for a in axes))
        hit = self.visible.get(memo)
        if hit is None:
            unit = self.pp.preprocess(path, target=target, defines={a.name: a.default for a in axes},
                                      unknown=[a.name for a in axes])
            self.log.append(f"{self._rel(path)}@{target} (axis scan)")
            used = unit.used_identifiers
            hit = self.visible[memo] = tuple(sorted(a.name for a in axes if a.name in used))
            self.visible_deps[memo] = frozenset(unit.files) | frozenset(unit.probes)
        return hit

    def stage_unit(self, program: Program, stage: str, target: str, key: VariantKey) -> Unit:
        values = key.defines
        path = self.manifest.stage_path(program, stage)
        projection = tuple((name, values[name]) for name in self.visible_axes(program, stage, target))
        memo = (path, target, projection)
        unit = self.units.get(memo)
        if unit is None:
            unit = self.pp.preprocess(path, target=target, defines=dict(projection))
            self.log.append(self.describe(memo))
            self.units[memo] = unit
            for dep in (*unit.files, *unit.probes):
                self.by_file.setdefault(dep, set()).add(memo)
        return unit

    def resolve(self, key: VariantKey, target: str) -> VariantBuild:
        program = self.manifest.programs.get(key.program)
        if program is None:
            raise ManifestError(f"unknown program {key.program}", None)
        units = {stage: self.stage_unit(program, stage, target, key) for stage in program.stages}
        return VariantBuild(key, target, units, program_hash(units))

    def matrix(self, program: Program, target: str, keys=None) -> list[VariantBuild]:
        return [self.resolve(k, target) for k in (keys if keys is not None else self.all_keys(program))]

    def invalidate_files(self, paths: set[str], keep_axis_scans: set[str] = frozenset()) -> dict[str, str]:
        """Drop what depends on ``paths`` (read, or looked up and missing): {entry: reason}.

        Axis scans survive edits of ``keep_axis_scans`` (code-only edits that cannot change
        which axes a stage sees).
        """
        reasons: dict[str, set] = {}
        self.dropped = []
        for path in paths:
            for memo in self.by_file.pop(path, ()):
                unit = self.units.pop(memo, None)
                if unit is not None:
                    self.dropped.append(unit)
                if unit is not None or self.describe(memo) in reasons:
                    reasons.setdefault(self.describe(memo), set()).add(self._rel(path))
        for memo, deps in list(self.visible_deps.items()):
            if (paths - keep_axis_scans) & deps:
                del self.visible[memo], self.visible_deps[memo]
        return {k: "depends on " + ", ".join(sorted(v)) for k, v in reasons.items()}

    def _rel(self, path: str) -> str:
        return os.path.relpath(path, self.manifest.root)

    def describe(self, memo: tuple) -> str:
        path, target, projection = memo
        return f"{self._rel(path)}@{target}[{','.join(f'{k}={v}' for k, v in projection)}]"


@dataclass
class ProgramReport:
    requested: int           # variant keys x targets
    unique: int              # distinct compiled programs
    unique_texts: int        # distinct stage texts
    effective: list[str]     # axes that change some stage's text
    dead: list[str]          # axes that change nothing (likely dead configuration)
    per_target: dict

    def as_json(self) -> dict:
        return {"requested": self.requested, "unique": self.unique, "unique_texts": self.unique_texts,
                "effective": self.effective, "dead": self.dead, "per_target": self.per_target}


def analyse_program(resolver: VariantResolver, program: Program, targets=None) -> ProgramReport:
    """Counts and effective/dead axes of one program over its whole variant matrix."""
    targets = targets or resolver.manifest.targets
    keys = resolver.all_keys(program)
    programs, texts, effective, per_target = set(), set(), set(), {}
    for target in targets:
        builds = resolver.matrix(program, target, keys)
        target_programs = {b.program_hash for b in builds}
        programs |= {(target, h) for h in target_programs}
        texts |= {(stage, u.canonical_hash) for b in builds for stage, u in b.units.items()}
        per_target[target] = {"requested": len(builds), "unique": len(target_programs)}
        by_key = {b.key: b.program_hash for b in builds}
        for axis in program.axes:
            if axis.name in effective:
                continue
            groups: dict = {}
            for key, h in by_key.items():
                rest = tuple(kv for kv in key.values if kv[0] != axis.name)
                groups.setdefault(rest, set()).add(h)
            if any(len(hs) > 1 for hs in groups.values()):
                effective.add(axis.name)
    names = [a.name for a in program.axes]
    return ProgramReport(
        requested=len(keys) * len(targets), unique=len(programs), unique_texts=len(texts),
        effective=[n for n in names if n in effective], dead=[n for n in names if n not in effective],
        per_target=per_target)
