"""Which branch of an ``#if``/``#ifdef``/``#ifndef``/``#elif`` group each variant takes.

Decided by the build core's own walk (``preprocess._Walk``, three-valued conditions): a walk of
each program's stage file with every axis unknown tells whether the group's conditions depend
on an axis at all (a value known there is the same in every variant), and which axes they read;
then one walk per distinct value of those axes over the program's reachable variants (the
others still unknown) decides the group, falling back to walks with every axis known where an
enclosing conditional is still open.  The outcomes are then told per variant set
(``[sets.GROUP.NAME]``) and toggle value, as a frame combines them (``variant_sets.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import ShaderkitError
from ..expr import UNKNOWN
from ..preprocess import Preprocessor, _Walk
from ..source import Directive, FileScan

OPENERS = ("if", "ifdef", "ifndef")
NOT_REACHED = ()          # the group's file is not walked, or an enclosing branch is skipped
NO_BRANCH = -1            # every condition false and no #else
UNDECIDED = -2            # a condition the tool cannot decide (a driver's extension macro)


@dataclass
class Group:
    path: str
    directives: list[tuple[int, str, str]] = field(default_factory=list)   # (line, name, rest): #if .. #else
    endif: int | None = None

    @property
    def lines(self) -> frozenset[int]:
        return frozenset(line for line, name, _ in self.directives if name != "else")

    def label(self, branch: int) -> str:
        if branch == NO_BRANCH:
            where = f"`#endif`, line {self.endif + 1}" if self.endif is not None else "`#endif`"
            return f"no branch (skips to {where})"
        if branch == UNDECIDED:
            return "not decided by the tool (depends on the driver's macros)"
        line, name, _ = self.directives[branch]
        return f"`#{name}` branch (line {line + 1})"


def group_at(scan: FileScan, line: int) -> Group | None:
    """The conditional group whose ``#if``/``#ifdef``/``#ifndef``/``#elif``/``#else``/``#endif``
    directive covers 0-based ``line``."""
    stack: list[tuple[Group, bool]] = []
    for it in scan.items:
        if not isinstance(it, Directive) or it.name not in OPENERS + ("elif", "else", "endif"):
            continue
        hit = it.line <= line < it.line + it.nlines
        if it.name in OPENERS:
            stack.append((Group(scan.path, [(it.line, it.name, it.rest.strip())]), hit))
        elif stack:
            group, was_hit = stack[-1]
            if it.name == "endif":
                stack.pop()
                group.endif = it.line
                if was_hit or hit:
                    return group
            else:
                group.directives.append((it.line, it.name, it.rest.strip()))
                if hit:
                    stack[-1] = (group, True)
    for group, was_hit in stack:   # an unterminated group: still say what we can
        if was_hit:
            return group
    return None


class _NoMemo(dict):
    """No expansion memo: a replayed include would not evaluate its conditionals again."""

    def get(self, key, default=None):
        return default

    def __setitem__(self, key, value):
        pass


class _Recorder(_Walk):
    """A walk that records every evaluation of the watched group's conditions."""

    def __init__(self, pp, path, defines, target, unknown, group: Group):
        super().__init__(pp, path, defines, target, unknown)
        self.watch_path = group.path
        self.watch_lines = group.lines
        self.records: list[tuple] = []   # (line, value, unknown depth, unknown names read)
        self.open_names: dict[str, None] = {}   # unknown names of every undecided condition, in order

    def _evaluate(self, scan, d, site):
        n = len(self.table.log)
        value = super()._evaluate(scan, d, site)
        watched = scan.path == self.watch_path and d.line in self.watch_lines
        if value is None or watched:
            defs = self.table.defs
            unknown = tuple(x for x in dict.fromkeys(self.table.log[n:])
                            if self.table.lookup_in(defs, x) is UNKNOWN)
            if value is None:
                self.open_names.update(dict.fromkeys(unknown))
            if watched:
                self.records.append((d.line, value, self.unknown_depth, unknown))
        return value


@dataclass
class WalkResult:
    outcome: tuple            # per inclusion of the file: branch index, NO_BRANCH or UNDECIDED
    complete: bool            # decided in every inclusion, none inside an undecided branch
    unknown_names: tuple      # what left the group's conditions open, then any other open ones


def _decide(group: Group, values: dict) -> int | None:
    for k, (_, name, _) in enumerate(group.directives):
        if name == "else":
            return k
        if k not in values or values[k] is None:
            return None
        if values[k]:
            return k
    return NO_BRANCH


def _result(group: Group, records, open_names) -> WalkResult:
    index = {line: k for k, (line, name, _) in enumerate(group.directives) if name != "else"}
    first = group.directives[0][0]
    inclusions: list[tuple[int, dict]] = []
    unknown_names: dict = {}
    for line, value, depth, unknown in records:
        if line == first:
            inclusions.append((depth, {}))
        elif not inclusions:
            continue
        inclusions[-1][1][index[line]] = value
        if value is None:
            unknown_names.update(dict.fromkeys(unknown))
    outcome, complete = [], True
    for depth, values in inclusions:
        branch = _decide(group, values)
        if branch is None or depth:
            complete = False
        outcome.append(UNDECIDED if branch is None else branch)
    own = tuple(unknown_names)
    return WalkResult(tuple(outcome), complete, own + tuple(n for n in open_names if n not in unknown_names))


def _driver_name(name: str) -> bool:
    return name.startswith("GL_") or name in ("__LINE__", "__FILE__")


@dataclass
class Decision:
    """One program and target: how its reachable variants decide the group."""
    program: str
    target: str
    decided: WalkResult | None = None          # the same for every variant (no axis read)
    axes: tuple[str, ...] = ()                 # the axes its conditions depend on
    leaves: list = field(default_factory=list)  # (partial assignment, outcome): a partition of the keys
    error: str | None = None

    def outcome(self, frame: dict):
        for assigned, outcome in self.leaves:
            if all(frame.get(a) == v for a, v in assigned.items()):
                return outcome
        return None


class BranchOracle:
    """Walks on one preprocessor (its scan cache: the editor's buffers over the disk)."""

    def __init__(self, pp: Preprocessor, manifest):
        self.pp = pp
        self.manifest = manifest
        pp.expansions = _NoMemo()
        pp.walks_seen = _NoMemo()
        self.walks = 0

    def _walk(self, stage: str, target: str, defines: dict, unknown, group: Group) -> WalkResult:
        self.walks += 1
        w = _Recorder(self.pp, stage, defines, target, unknown, group)
        w.run()
        return _result(group, w.records, w.open_names)

    def decide(self, program, stage: str, target: str, group: Group) -> Decision:
        """A decision diagram over the axes: a walk with some axes known decides the group for
        every variant that extends them, or names the axis to split on next (the first one
        its conditions, or an enclosing one, could not decide)."""
        out = Decision(program.name, target)
        axes = [a.name for a in program.axes if a.applies_to(target)]
        try:
            first = self._walk(stage, target, {}, axes, group)
            if not first.outcome or UNDECIDED not in first.outcome or all(map(_driver_name, first.unknown_names)):
                out.decided = first   # reads no axis (or is never compiled): one answer for all
                return out
            keys = list({tuple(sorted((a, v) for a, v in key.items() if a in axes)): None
                         for key in self.manifest.scenes.reachable(list(program.axes))})
            keys = [dict(k) for k in keys]
            split_on: dict[str, None] = {}

            def split(assigned: dict, here: list, r: WalkResult) -> None:
                if r.complete or not here:
                    out.leaves.append((assigned, r.outcome))
                    return
                axis = next((n for n in r.unknown_names if n in axes and n not in assigned), None)
                if axis is None:   # nothing left to split on: each variant with every axis known
                    for key in here:
                        out.leaves.append((key, self._walk(stage, target, key, (), group).outcome))
                    return
                split_on[axis] = None
                for value in dict.fromkeys(k[axis] for k in here):
                    sub = {**assigned, axis: value}
                    split(sub, [k for k in here if k[axis] == value],
                          self._walk(stage, target, sub, [a for a in axes if a not in sub], group))

            split({}, keys, first)
            out.axes = tuple(a for a in axes if a in split_on)
        except ShaderkitError as err:
            out.error = str(err)
        return out


# -- telling it per variant set -------------------------------------------------------------
def _frames(scenes, relevant: set):
    """(set choice per group, toggle values, normalised frame) over the sets and toggles that
    touch ``relevant`` axes; the group and toggle names come first."""
    return scenes.labelled_frames(None, relevant)


def _outcome_text(group: Group, outcome: tuple) -> str:
    if outcome == NOT_REACHED:
        return "not compiled (an enclosing `#if` or the `#include` is skipped)"
    parts = [group.label(b) for b in outcome]
    if len(set(parts)) == 1:
        return parts[0]
    return "; ".join(f"inclusion {k + 1}: {p}" for k, p in enumerate(parts))


def _values_text(name: str, values) -> str:
    return f"{name} = {', '.join(str(v) for v in values)}"


def describe(decision: Decision, group: Group, scenes) -> list[str]:
    """Markdown lines for one program and target (without its header)."""
    if decision.error:
        return [f"- cannot walk: {decision.error}"]
    if decision.decided is not None:
        r = decision.decided
        if not r.outcome:
            return ["- not compiled in any variant (an enclosing `#if` or the `#include` is skipped)"]
        where = "" if r.complete else " (where compiled)"
        return [f"- every variant{where}: {_outcome_text(group, r.outcome)}"]
    groups, toggles, rows = _frames(scenes, scenes.relevant_axes(decision.axes))
    table: dict[tuple, dict] = {}
    for choice, combo, frame in rows:
        outcome = decision.outcome(frame)
        if outcome is None:   # an assignment no reachable variant of this program has
            continue
        table.setdefault(choice, {})[combo] = outcome
    outcomes = {o for per in table.values() for o in per.values()}
    if len(outcomes) == 1:
        return [f"- every reachable variant: {_outcome_text(group, outcomes.pop())}"]
    if not groups:   # only toggles change it: one line per outcome
        return [f"- {part}" for part in _toggle_split(group, toggles, table[()], scenes)]
    texts: dict[tuple, list[str]] = {}
    for choice, per in table.items():
        texts.setdefault(tuple(_toggle_split(group, toggles, per, scenes)), []).append(
            _choice_label(groups, choice, scenes))

    def row(label: str, parts: tuple) -> str:
        if len(parts) == 1:
            return f"- {label}: {parts[0]}"
        return f"- {label}:\n" + "\n".join(f"  - {p}" for p in parts)

    if len(texts) > 1 and len(table) > 6:   # many combinations of sets: the exceptions, then the rest
        common = max(texts, key=lambda t: len(texts[t]))
        return [row(_labels(labels), parts) for parts, labels in texts.items() if parts != common] + \
            [row("any other combination of sets", common)]
    return [row(_labels(labels), parts) for parts, labels in texts.items()]


def _choice_label(groups, choice, scenes) -> str:
    if not groups:
        return "no set" if scenes.sets else "the defaults"
    chosen = [f"`{s.qualified}`" for s in choice if s is not None]
    if len(groups) == 1:
        return chosen[0] if chosen else f"no {groups[0]} set"
    if not chosen:
        return "no set"
    others = [g for g, s in zip(groups, choice) if s is None]
    return " + ".join(chosen) + (f" (no {', '.join(others)} set)" if others else "")


def _labels(labels: list[str], most: int = 8) -> str:
    return ", ".join(labels[:most]) + (f" and {len(labels) - most} more" if len(labels) > most else "")


def _toggle_split(group: Group, toggles: list, per: dict, scenes) -> list[str]:
    """One row's outcome over the toggles' values: one text, or one per outcome with the
    values of the toggles that change it."""
    if len(set(per.values())) == 1:
        return [_outcome_text(group, next(iter(per.values())))]
    matter = [k for k, name in enumerate(toggles)
              if any(per.get(c[:k] + (v,) + c[k + 1:], o) != o for c, o in per.items()
                     for v in scenes.toggles[name])]
    split: dict[tuple, list] = {}
    for combo, outcome in per.items():
        keys = split.setdefault(outcome, [])
        key = tuple(combo[k] for k in matter)
        if key not in keys:
            keys.append(key)
    parts = []
    for outcome, keys in split.items():
        if len(matter) == 1:
            cond = _values_text(toggles[matter[0]], sorted(k[0] for k in keys))
        else:
            cond = " or ".join("(" + ", ".join(f"{toggles[m]} = {v}" for m, v in zip(matter, k)) + ")"
                               for k in sorted(keys))
        parts.append(f"{cond} (toggle): {_outcome_text(group, outcome)}")
    return parts


def hover(group: Group, decisions: list[Decision], scenes, rel) -> str:
    """The hover's Markdown: the group, the axes it reads, then per program and target."""
    opener = group.directives[0]
    span = f"lines {opener[0] + 1}-{group.endif + 1}" if group.endif is not None else f"line {opener[0] + 1}"
    axes = sorted({a for d in decisions for a in d.axes})
    head = f"**`#{opener[1]} {' '.join(opener[2].split())}`** ({rel(group.path)}, {span})"
    if not decisions:
        return head + "\n\nNo program of programs.toml compiles this file: no variant decides it."
    blocks: dict[tuple, list[str]] = {}
    for d in decisions:
        blocks.setdefault(tuple(describe(d, group, scenes)), []).append(d)
    parts = [head]
    all_decided = all(d.decided is not None for d in decisions)
    if all_decided:
        parts.append("Reads no variant axis: decided the same for every variant" +
                     (" (of each program and target):" if len(blocks) > 1 else ":"))
    else:
        parts.append(f"Reads the ax{'es' if len(axes) > 1 else 'is'} {', '.join(axes)}: the branch per "
                     "variant set and toggle value (a frame takes at most one set per group):")
    for lines, ds in blocks.items():
        programs = list(dict.fromkeys(d.program for d in ds))
        targets = list(dict.fromkeys(d.target for d in ds))
        who = (f"program{'s' if len(programs) > 1 else ''} {', '.join(programs)}, "
               f"target{'s' if len(targets) > 1 else ''} {', '.join(targets)}")
        parts.append(f"*{who}*\n" + "\n".join(lines))
    return "\n\n".join(parts)
