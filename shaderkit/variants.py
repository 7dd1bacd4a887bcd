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
import os
from dataclasses import dataclass

from .preprocess import Preprocessor
from .programs import Manifest, ManifestError, Program
from .pieces import RunPieces
from .splice import same_structure, splice_unit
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
        self.node_texts: dict[tuple, tuple] = {}          # node -> its scan's text (hash, -D lines)
        self.units: dict[tuple, Unit] = {}                # (path, target, assigned, decided) -> leaf
        self.by_file: dict[str, set] = {}                 # file or probe -> leaf keys
        self.children: dict[tuple, tuple] = {}            # (node, axis, value) -> child node
        self.siblings: dict[tuple, tuple] = {}            # (node, axis, text hash) -> child node
        self.written_axes: set[tuple] = set()             # (file, target, axis) used in code
        self.dropped: list[Unit] = []                     # leaves the last invalidation removed
        self.pending: dict[tuple, tuple] = {}             # leaf -> (old unit, {path: old scan})
        self.pieces = RunPieces()
        self.log: list[str] = []                          # every preprocess run, in order

    # -- keys ----------------------------------------------------------------------------
    def key(self, program: Program, values: dict | None = None) -> VariantKey:
        values = dict(values or {})
        self.manifest.check_defines(values, program)
        full = {a.name: a.default for a in program.axes}
        full.update({k: int(str(v), 0) for k, v in values.items()})
        self.manifest.scenes.check_key(program.name, full)
        return VariantKey.of(program.name, full)

    def all_keys(self, program: Program) -> list[VariantKey]:
        """The full matrix: every assignment of the program's axes that its constraints allow."""
        return [VariantKey.of(program.name, values) for values in self.manifest.scenes.valid_keys(list(program.axes))]

    def reachable_keys(self, program: Program, sets=None) -> list[VariantKey]:
        """The keys the manifest's variant sets (or the given ones) and toggles reach."""
        return [VariantKey.of(program.name, values)
                for values in self.manifest.scenes.reachable(list(program.axes), sets)]

    # -- resolution ----------------------------------------------------------------------
    # Memo keys name the stage FILE, not the program: a text depends only on the file, the
    # target and the values of the axes it sees, so programs sharing a stage share its texts
    # and a manifest edit keeps every text whose inputs did not change.
    def stage_unit(self, program: Program, stage: str, target: str, key: VariantKey) -> Unit:
        values = key.defines
        node = self.stage_root(program, stage, target)
        while visible := self.visible(node):
            node = self._child(node, visible[0], values[visible[0]])
        return self.leaf_unit(node)

    def stage_root(self, program: Program, stage: str, target: str) -> tuple:
        path = self.manifest.stage_path(program, stage)
        names = tuple(a.name for a in program.axes if a.applies_to(target))
        return (path, target, names, (), frozenset())

    def visible(self, node: tuple) -> tuple[str, ...]:
        """The axes ``node``'s text still uses, in program order (scanned if not known): () at a leaf."""
        visible = self.nodes.get(node)
        if visible is None or (not visible and _leaf(node) not in self.units):
            self._scan(node)
            visible = self.nodes[node]
        return visible

    def node_text(self, node: tuple) -> tuple:
        """``node``'s scan text as (hash, injected define lines), which fix its canonical text."""
        if node not in self.node_texts:
            self._scan(node)
        return self.node_texts[node]

    def leaf_unit(self, node: tuple) -> Unit:
        return self.units[_leaf(node)]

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
        unit = self._spliced(self.pending.pop(_leaf(node), None))
        if unit is None:
            unit = self.pp.preprocess(path, target=target, unknown=rest,
                                      defines={n: v for n, v in assigned if n not in decided},
                                      decided={n: v for n, v in assigned if n in decided})
        self.pieces.apply(unit)   # identity from per-run pieces that the tree's texts share
        used = unit.used_identifiers
        visible = tuple(n for n in rest if n in used)
        self.nodes[node] = visible
        self.node_texts[node] = (unit.text_hash, tuple(unit.define_lines.items()))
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

    def invalidate_files(self, paths: set[str], keep_axis_scans: set[str] = frozenset(),
                         old_scans: dict | None = None) -> dict[str, str]:
        """Drop what depends on ``paths`` (read, or looked up and missing): {entry: reason}.

        Tree nodes survive edits of ``keep_axis_scans`` (code-only edits that cannot change
        which axes a stage sees); their leaves' texts are made again, by splicing the edited
        files' new code lines in where ``old_scans`` (path -> scan before the edit) allows.
        """
        reasons: dict[str, set] = {}
        self.dropped = []
        old_scans = old_scans or {}
        via: dict[tuple, set] = {}
        for path in paths:
            for leaf in self.by_file.pop(path, ()):
                via.setdefault(leaf, set()).add(path)
        for leaf, edited in via.items():
            unit = self.units.pop(leaf, None)
            if unit is not None:
                self.dropped.append(unit)
                if edited <= keep_axis_scans and edited <= old_scans.keys():
                    self.pending[leaf] = (unit, {p: old_scans[p] for p in edited})
            if unit is not None or self.describe(leaf) in reasons:
                reasons.setdefault(self.describe(leaf), set()).update(self._rel(p) for p in edited)
        structural = paths - keep_axis_scans
        for node, deps in list(self.node_deps.items()):
            if paths & deps:
                self.node_texts.pop(node, None)
            if structural & deps:
                del self.nodes[node], self.node_deps[node]
        if structural:  # links to dropped nodes are recomputed on the way down
            self.children = {k: v for k, v in self.children.items() if k[0] in self.nodes and v in self.nodes}
            self.siblings = {k: v for k, v in self.siblings.items() if k[0] in self.nodes and v in self.nodes}
        return {k: "depends on " + ", ".join(sorted(v)) for k, v in reasons.items()}

    def _spliced(self, pending) -> Unit | None:
        """The pending leaf's new unit by splicing (None: preprocess it)."""
        if pending is None:
            return None
        unit, edits = pending
        for path, old in edits.items():
            try:
                new = self.pp.cache.get(path)
            except Exception:      # vanished or unreadable: the walk reports it properly
                return None
            if not same_structure(old, new) or (unit := splice_unit(unit, path, old, new)) is None:
                return None
        return unit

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
    """Counts and effective/dead axes of one program over its whole variant matrix.

    The matrix is not enumerated: its stages' trees are walked together (``_JointWalk``), so
    the work follows the number of distinct stage texts (about one scan each), not of keys.
    """
    targets = targets or resolver.manifest.targets
    key_count = resolver.manifest.scenes.count_valid(list(program.axes))
    programs, texts, effective, per_target = set(), set(), set(), {}
    for target in targets:
        walk = _JointWalk(resolver, program, target)
        programs |= {(target, h) for h in walk.programs}
        texts |= walk.texts
        effective |= walk.effective
        per_target[target] = {"requested": key_count, "unique": len(walk.programs)}
    names = [a.name for a in program.axes]
    return ProgramReport(
        requested=key_count * len(targets), unique=len(programs), unique_texts=len(texts),
        effective=[n for n in names if n in effective], dead=[n for n in names if n not in effective],
        per_target=per_target)


class _JointWalk:
    """The key -> program hash function of a program on one target, as an ordered decision diagram.

    A state is one tree node per stage.  It branches on the first axis (program order) that
    any of its nodes sees; only the nodes that see it move.  A child node sees only axes after
    the one just decided (checked), so every path decides axes in program order.  States are
    known by their nodes' scan texts: a node's subtree follows from its text (deciding an axis
    in the file gives what deciding it in the text would, as for the resolver's siblings), so
    a state that several paths reach with equal texts is walked once.

    Each state gets the number of its function in reduced form: a leaf's is its program hash's;
    an inner state whose children all have one number takes it, else the numbers of
    (axis, children's numbers) are shared.  Bottom up, a state's number is that of (first axis
    its function depends on, its restrictions to each value): equal numbers iff equal functions.
    Hence axis X is effective (two keys that differ only in X give different programs) iff some
    state branching on X has children with different numbers:
      - those children's functions differ at some values of the later axes; with the path to
        the state and either value of X these make two such keys;
      - two such keys walk one path to a state branching on X (without one they would end at
        the same leaf); below it they agree on every axis but reach different programs.
    """

    def __init__(self, resolver: VariantResolver, program: Program, target: str):
        self.resolver = resolver
        self.stages = tuple(program.stages)
        self.position = {a.name: k for k, a in enumerate(program.axes)}
        self.values = {a.name: a.values for a in program.axes}
        self.numbers: dict[tuple, int] = {}   # reduced function -> its number
        self.states: dict[tuple, int] = {}    # state (its nodes' texts) -> its function's number
        self.programs: set[str] = set()
        self.texts: set[tuple[str, str]] = set()      # (stage, canonical hash)
        self.effective: set[str] = set()
        self.function_number(tuple(resolver.stage_root(program, stage, target) for stage in self.stages))

    def function_number(self, state: tuple) -> int:
        visible = [self.resolver.visible(node) for node in state]
        identity = tuple((self.resolver.node_text(node), seen) for node, seen in zip(state, visible))
        number = self.states.get(identity)
        if number is not None:
            return number
        firsts = [seen[0] for seen in visible if seen]
        if not firsts:
            units = {stage: self.resolver.leaf_unit(node) for stage, node in zip(self.stages, state)}
            reduced = ("program", program_hash(units))
            self.programs.add(reduced[1])
            self.texts |= {(stage, unit.canonical_hash) for stage, unit in units.items()}
        else:
            axis = min(firsts, key=self.position.__getitem__)
            children = tuple(self.function_number(self._step(state, visible, axis, value))
                             for value in self.values[axis])
            if len(set(children)) == 1:  # the function does not depend on axis here
                self.states[identity] = children[0]
                return children[0]
            self.effective.add(axis)
            reduced = (axis, children)
        number = self.states[identity] = self.numbers.setdefault(reduced, len(self.numbers))
        return number

    def _step(self, state: tuple, visible: list, axis: str, value: int) -> tuple:
        child = []
        for node, seen in zip(state, visible):
            if seen and seen[0] == axis:
                node = self.resolver._child(node, axis, value)
                passed = [a for a in self.resolver.visible(node) if self.position[a] <= self.position[axis]]
                if passed:  # scans keep every undecided branch, so a child sees no new axis
                    raise RuntimeError(f"{self.resolver.describe(_leaf(node))} sees {passed[0]} after "
                                       f"deciding {axis}: the joint walk needs axes in program order")
            child.append(node)
        return tuple(child)
