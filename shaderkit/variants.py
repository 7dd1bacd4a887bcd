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
    """Resolves variants of a manifest's programs by a decision tree over the axes a stage sees.

    A node is (stage file, target, axis names, values assigned so far): its scan preprocesses
    the file with the assigned values and every other axis unknown, and lists the unassigned
    axes the text still uses.  Assigning them one at a time (in manifest order) reaches a leaf
    where none is left: that scan's text is the stage text for every key on the path.  So an
    axis that only matters under another's value (OVERLAY_POSTSHADING under OVERLAY_MODE >= 100)
    is never enumerated where it cannot matter.
    """

    def __init__(self, manifest: Manifest, preprocessor: Preprocessor | None = None):
        self.manifest = manifest
        self.pp = preprocessor or Preprocessor([manifest.root])
        self.nodes: dict[tuple, tuple[str, ...]] = {}      # node -> axes still visible
        self.node_deps: dict[tuple, frozenset[str]] = {}   # files and probes of its scan
        self.units: dict[tuple, Unit] = {}                # (path, target, assigned, decided) -> leaf
        self.by_file: dict[str, set] = {}                 # file or probe -> leaf keys
        self.children: dict[tuple, tuple] = {}            # (node, axis, value) -> child node
        self.siblings: dict[tuple, tuple] = {}            # (node, axis, text hash) -> child node
        self.written_axes: set[tuple] = set()             # (file, target, axis) used in code
        self.dropped: list[Unit] = []                     # leaves the last invalidation removed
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
    def stage_unit(self, program: Program, stage: str, target: str, key: VariantKey) -> Unit:
        path = self.manifest.stage_path(program, stage)
        names = tuple(a.name for a in program.axes if a.applies_to(target))
        values = key.defines
        node = (path, target, names, (), frozenset())
        while True:
            visible = self.nodes.get(node)
            if visible is None or (not visible and _leaf(node) not in self.units):
                self._scan(node)
                visible = self.nodes[node]
            if not visible:
                return self.units[_leaf(node)]
            node = self._child(node, visible[0], values[visible[0]])

    def _child(self, node: tuple, axis: str, value: int) -> tuple:
        """The node below ``node`` for axis = value; equivalent siblings share one subtree.

        An axis whose value only decided conditionals (its name is gone from the text) is
        passed as decided, without a #define line; siblings whose texts are then equal have
        equal subtrees (every later decision sees the same text), so the first one serves all.
        """
        memo = (node, axis, value)
        hit = self.children.get(memo)
        if hit is not None and hit in self.nodes:
            return hit
        path, target, names, assigned, decided = node
        child_assigned = tuple(sorted(assigned + ((axis, value),)))
        written = (path, target, names, child_assigned, decided)
        if (path, target, axis) in self.written_axes:
            child = written
            self._scan(child)
        else:
            child = (path, target, names, child_assigned, decided | {axis})
            unit = self._scan(child)
            if axis in unit.used_identifiers:  # the code itself uses it: it needs its define
                self.written_axes.add((path, target, axis))
                child = written
                self._scan(child)
            else:
                sig = (node, axis, unit.text_hash)
                rep = self.siblings.get(sig)
                if rep is not None and rep in self.nodes:
                    child = rep
                else:
                    self.siblings[sig] = child
        self.children[memo] = child
        return child

    def _scan(self, node: tuple) -> Unit:
        path, target, names, assigned, decided = node
        known = dict(assigned)
        rest = [n for n in names if n not in known]
        unit = self.pp.preprocess(path, target=target, unknown=rest,
                                  defines={n: v for n, v in assigned if n not in decided},
                                  decided={n: v for n, v in assigned if n in decided})
        used = unit.used_identifiers
        visible = tuple(n for n in rest if n in used)
        self.nodes[node] = visible
        self.node_deps[node] = frozenset(unit.files) | frozenset(unit.probes)
        leaf = _leaf(node)
        if visible:
            self.log.append(self.describe(leaf) + " (axis scan)")
        else:
            self.units[leaf] = unit
            for dep in (*unit.files, *unit.probes):
                self.by_file.setdefault(dep, set()).add(leaf)
            self.log.append(self.describe(leaf))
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

        Tree nodes survive edits of ``keep_axis_scans`` (code-only edits that cannot change
        which axes a stage sees); their leaves' texts are scanned again.
        """
        reasons: dict[str, set] = {}
        self.dropped = []
        for path in paths:
            for leaf in self.by_file.pop(path, ()):
                unit = self.units.pop(leaf, None)
                if unit is not None:
                    self.dropped.append(unit)
                if unit is not None or self.describe(leaf) in reasons:
                    reasons.setdefault(self.describe(leaf), set()).add(self._rel(path))
        structural = paths - keep_axis_scans
        for node, deps in list(self.node_deps.items()):
            if structural & deps:
                del self.nodes[node], self.node_deps[node]
        if structural:  # links to dropped nodes are recomputed on the way down
            self.children = {k: v for k, v in self.children.items() if k[0] in self.nodes and v in self.nodes}
            self.siblings = {k: v for k, v in self.siblings.items() if k[0] in self.nodes and v in self.nodes}
        return {k: "depends on " + ", ".join(sorted(v)) for k, v in reasons.items()}

    def _rel(self, path: str) -> str:
        return os.path.relpath(path, self.manifest.root)

    def describe(self, leaf: tuple) -> str:
        path, target, assigned, _ = leaf
        return f"{self._rel(path)}@{target}[{','.join(f'{k}={v}' for k, v in assigned)}]"


def _leaf(node: tuple) -> tuple:
    path, target, _, assigned, decided = node
    return (path, target, assigned, decided)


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
