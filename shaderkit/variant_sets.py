"""What a scene needs, declared once in the manifest: constraints, toggles and variant sets.

::

    [axes.CSM_BIAS_FIX] when = { CSM_ENABLED = 1 }     a constraint: the axis applies only
                                                        when the others have these values;
                                                        elsewhere it keeps its default
    [toggles] OVERLAY_MODE = "all"                      values a viewer switches per frame
    [sets.shadows.fixed] axes = { CSM_ENABLED = 1, ... } a named partial assignment; a frame
                         runtime = { ... }              takes at most one set per group

    frames = (no set | one set) per group  x  every toggle value, normalised by the constraints
    reachable keys of a program = the frames projected onto its axes

A key that breaks a constraint is not a variant: a request for one is an error naming the
constraint.  Axes outside a program are free when a program key is checked: the key is a
variant if some frame extends it (``first_conflict``).
"""

from __future__ import annotations

import difflib
import itertools
import math
import re
from dataclasses import dataclass, field

from .errors import ManifestError, Site

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*")


@dataclass(frozen=True)
class Constraint:
    """``axis`` may leave its default only where every listed axis has one of its values."""

    axis: str
    requires: tuple[tuple[str, frozenset[int]], ...]
    site: Site

    def holds(self, values: dict) -> bool:
        return all(values[a] in allowed for a, allowed in self.requires)

    def describe(self) -> str:
        parts = [f"{a} = {sorted(v)[0]}" if len(v) == 1 else f"{a} in {sorted(v)}" for a, v in self.requires]
        return f"{self.axis} applies only when {' and '.join(parts)} ({self.site})"


@dataclass(frozen=True)
class VariantSet:
    group: str
    name: str
    values: tuple[tuple[str, int], ...]   # the axes it assigns, sorted
    runtime: tuple[tuple[str, object], ...] = ()   # renderer parameters (not compiled in)
    doc: str = ""
    site: Site | None = None

    @property
    def qualified(self) -> str:
        return f"{self.group}.{self.name}"


@dataclass
class SceneModel:
    axes: dict                                       # name -> Axis (values, default)
    constraints: dict[str, Constraint] = field(default_factory=dict)
    toggles: dict[str, tuple[int, ...]] = field(default_factory=dict)
    sets: dict[str, VariantSet] = field(default_factory=dict)   # qualified name -> set
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self):
        self.order = _topological(self.axes, self.constraints)

    # -- single assignments ------------------------------------------------------------------
    def normalize(self, values: dict) -> dict:
        """Every axis whose constraint fails back at its default (``values`` names every axis it needs)."""
        out = dict(values)
        for name in self.order:
            c = self.constraints[name]
            if name in out and out[name] != self.axes[name].default and not c.holds(
                    {a: out.get(a, self.axes[a].default) for a, _ in c.requires}):
                out[name] = self.axes[name].default
        return out

    def first_conflict(self, fixed: dict) -> Constraint | None:
        """The constraint no extension of ``fixed`` can meet (other axes chosen freely), or None."""
        allowed: dict[str, frozenset[int]] = {}
        todo = [x for x, v in fixed.items() if x in self.constraints and v != self.axes[x].default]
        expanded = set()
        while todo:
            x = todo.pop()
            if x in expanded:
                continue
            expanded.add(x)
            c = self.constraints[x]
            for a, vals in c.requires:
                if a in fixed:
                    if fixed[a] not in vals:
                        return c
                    continue
                narrowed = allowed.get(a, frozenset(self.axes[a].values)) & vals
                if not narrowed:
                    return c
                allowed[a] = narrowed
                if self.axes[a].default not in narrowed and a in self.constraints:
                    todo.append(a)
        return None

    def check_key(self, program_name: str, values: dict) -> None:
        conflict = self.first_conflict(values)
        if conflict is not None:
            shown = ",".join(f"{k}={v}" for k, v in sorted(values.items()))
            raise ManifestError(f"{program_name}[{shown}] is not a variant: {conflict.describe()}",
                                conflict.site)

    # -- the full matrix -------------------------------------------------------------------------
    def valid_combos(self, axes: list) -> tuple[list[dict], list]:
        """Constraint-valid value combinations of the constrained ``axes``, and the free ones."""
        tied = set(self.constraints) | {a for c in self.constraints.values() for a, _ in c.requires}
        bound = [a for a in axes if a.name in tied]
        free = [a for a in axes if a.name not in tied]
        combos = []
        for combo in itertools.product(*(a.values for a in bound)):
            values = dict(zip((a.name for a in bound), combo))
            if self.first_conflict(values) is None:
                combos.append(values)
        return combos, free

    def count_valid(self, axes: list) -> int:
        combos, free = self.valid_combos(axes)
        return len(combos) * math.prod(len(a.values) for a in free)

    def valid_keys(self, axes: list):
        """Every constraint-valid assignment of ``axes`` (dicts), without testing the free axes."""
        combos, free = self.valid_combos(axes)
        names = [a.name for a in free]
        for values in combos:
            for rest in itertools.product(*(a.values for a in free)):
                yield {**values, **dict(zip(names, rest))}

    # -- sets --------------------------------------------------------------------------------
    def select(self, names) -> list[VariantSet]:
        """Sets by qualified name (``shadows.fixed``) or by a name unique across groups."""
        chosen = []
        for name in names:
            name = name.strip()
            if name in self.sets:
                chosen.append(self.sets[name])
                continue
            short = [s for s in self.sets.values() if s.name == name]
            if len(short) == 1:
                chosen.append(short[0])
                continue
            if len(short) > 1:
                raise ManifestError(f"set {name!r} is ambiguous: {', '.join(s.qualified for s in short)}", None)
            known = list(self.sets) + [s.name for s in self.sets.values()]
            raise ManifestError(f"unknown variant set {name!r}{_hint(name, known)} "
                                f"(sets: {', '.join(self.sets) or 'none declared'})", None)
        return chosen

    def frames(self, sets: list[VariantSet] | None = None, relevant: set | None = None):
        """Normalised frames: at most one of ``sets`` per group x every toggle value.

        Only ``relevant`` axes (default: all) are varied; the others stay at their defaults.
        """
        for _, _, frame in self.labelled_frames(sets, relevant)[2]:
            yield frame

    def labelled_frames(self, sets: list[VariantSet] | None = None, relevant: set | None = None):
        """``frames`` with what made each: (group names, toggle names, [(the set chosen per group
        or None, the toggle values, the normalised frame), ...])."""
        sets = list(self.sets.values()) if sets is None else sets
        relevant = set(self.axes) if relevant is None else relevant
        by_group: dict[str, list] = {}
        for s in sets:
            if any(a in relevant for a, _ in s.values):
                by_group.setdefault(s.group, []).append(s)
        toggles = [(a, v) for a, v in self.toggles.items() if a in relevant]
        defaults = {a.name: a.default for a in self.axes.values()}
        rows = []
        for choice in itertools.product(*([None] + g for g in by_group.values())):
            base = dict(defaults)
            for s in choice:
                if s is not None:
                    base.update(s.values)
            for combo in itertools.product(*(v for _, v in toggles)):
                frame = dict(base)
                frame.update(zip((a for a, _ in toggles), combo))
                rows.append((choice, combo, self.normalize(frame)))
        return list(by_group), [a for a, _ in toggles], rows

    def relevant_axes(self, axis_names) -> set[str]:
        """The axes whose values can change these axes' normalised values."""
        out, todo = set(), list(axis_names)
        while todo:
            a = todo.pop()
            if a not in out:
                out.add(a)
                if a in self.constraints:
                    todo += [r for r, _ in self.constraints[a].requires]
        return out

    def reachable(self, axes: list, sets: list[VariantSet] | None = None) -> list[dict]:
        """The distinct assignments of ``axes`` that the sets' frames reach, sorted."""
        names = [a.name for a in axes]
        seen = {tuple(f[n] for n in names) for f in self.frames(sets, self.relevant_axes(names))}
        return [dict(zip(names, combo)) for combo in sorted(seen)]


# -- parsing ----------------------------------------------------------------------------------
def parse_scene_model(data: dict, axes: dict, sites) -> SceneModel:
    """``data``: the manifest's TOML tables; ``sites``: a ``ManifestSites`` for file:line:col."""
    constraints = {}
    for name, spec in (data.get("axes") or {}).items():
        if isinstance(spec, dict) and "when" in spec:
            constraints[name] = _parse_constraint(name, spec["when"], axes, sites)
    model = SceneModel(axes, constraints)   # checks cycles
    for name in model.order:
        c = constraints[name]
        if model.first_conflict({name: next(v for v in axes[name].values if v != axes[name].default)}):
            raise ManifestError(f"contradictory constraints: {name} can never leave its default "
                                f"({c.describe()})", c.site)
    model.toggles = _parse_toggles(data.get("toggles", {}), axes, sites)
    model.sets = _parse_sets(data.get("sets", {}), model, sites)
    model.warnings += _useless_sets(model, data.get("programs", {}))
    return model


def _parse_constraint(name, when, axes, sites) -> Constraint:
    site = sites.key(("axes", name), "when")
    if not isinstance(when, dict) or not when:
        raise ManifestError(f"axes.{name}.when must be a table of AXIS = value or [values]", site)
    requires = []
    for other, vals in when.items():
        where = sites.key(("axes", name), other, within="when") or site
        if other not in axes:
            raise ManifestError(f"axes.{name}.when: unknown axis {other}{_hint(other, axes)}", where)
        if other == name:
            raise ManifestError(f"axes.{name}.when names the axis itself", where)
        vals = _values(vals, axes[other], f"axes.{name}.when.{other}", where)
        requires.append((other, frozenset(vals)))
    return Constraint(name, tuple(sorted(requires)), site)


def _values(raw, axis, what, site) -> list[int]:
    vals = raw if isinstance(raw, list) else [raw]
    if not vals or not all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
        raise ManifestError(f"{what} must be an integer or a non-empty list of integers", site)
    bad = [v for v in vals if v not in axis.values]
    if bad:
        raise ManifestError(f"{what}: {bad[0]} is not one of {axis.name}'s values {list(axis.values)}", site)
    return vals


def _parse_toggles(spec, axes, sites) -> dict[str, tuple[int, ...]]:
    if not isinstance(spec, dict):
        raise ManifestError("'toggles' must be a table of AXIS = \"all\" or [values]", sites.table(()))
    out = {}
    for name, vals in spec.items():
        site = sites.key(("toggles",), name)
        if name not in axes:
            raise ManifestError(f"toggles: unknown axis {name}{_hint(name, axes)}", site)
        out[name] = axes[name].values if vals == "all" else tuple(_values(vals, axes[name], f"toggles.{name}", site))
    return out


def _parse_sets(spec, model: SceneModel, sites) -> dict[str, VariantSet]:
    if not isinstance(spec, dict):
        raise ManifestError("'sets' must be a table of [sets.GROUP.NAME] tables", sites.table(()))
    out: dict[str, VariantSet] = {}
    assigned_by: dict[str, str] = {}          # axis -> group assigning it
    for group, members in spec.items():
        if not isinstance(members, dict) or not _NAME.fullmatch(group):
            raise ManifestError(f"sets.{group} must be a table of named sets ([sets.{group}.NAME])",
                                sites.table(("sets", group)))
        for name, body in members.items():
            site = sites.table(("sets", group, name))
            label = f"sets.{group}.{name}"
            if not isinstance(body, dict) or not _NAME.fullmatch(name):
                raise ManifestError(f"{label} must be a table", site)
            extra = set(body) - {"axes", "runtime", "doc"}
            if extra:
                raise ManifestError(f"{label}: unknown key(s) {sorted(extra)} (axes, runtime, doc)", site)
            values = body.get("axes", {})
            if not isinstance(values, dict) or not values:
                raise ManifestError(f"{label} is empty: it assigns no axis (axes = {{ AXIS = value, ... }})", site)
            checked = {}
            for axis, value in values.items():
                where = sites.key(("sets", group, name), axis, within="axes") or site
                if axis not in model.axes:
                    raise ManifestError(f"{label}: unknown axis {axis}{_hint(axis, model.axes)}", where)
                if isinstance(value, list):
                    raise ManifestError(f"{label}: {axis} takes one value (a set is one assignment; "
                                        f"list values a viewer switches under [toggles])", where)
                checked[axis] = _values(value, model.axes[axis], f"{label}.{axis}", where)[0]
                if axis in model.toggles:
                    raise ManifestError(f"{label}: {axis} is a toggle; a set cannot fix it", where)
                other = assigned_by.setdefault(axis, group)
                if other != group:
                    raise ManifestError(f"{label}: {axis} is assigned by group {other} too; "
                                        f"a frame combines one set per group", where)
            conflict = model.first_conflict(checked)
            if conflict is not None:
                raise ManifestError(f"{label} is not a variant: {conflict.describe()}", site)
            runtime = body.get("runtime", {})
            if not isinstance(runtime, dict):
                raise ManifestError(f"{label}.runtime must be a table of renderer parameters", site)
            doc = body.get("doc", "")
            if not isinstance(doc, str):
                raise ManifestError(f"{label}.doc must be a string", site)
            out[f"{group}.{name}"] = VariantSet(group, name, tuple(sorted(checked.items())),
                                                tuple(sorted(runtime.items())), doc, site)
    return out


def _useless_sets(model: SceneModel, programs: dict) -> list[str]:
    used = {a for spec in programs.values() if isinstance(spec, dict) for a in spec.get("axes", [])}
    warnings = []
    for s in model.sets.values():
        defaults = {a.name: a.default for a in model.axes.values()}
        frame = model.normalize({**defaults, **dict(s.values)})
        if not any(frame[a] != defaults[a] for a, _ in s.values if a in used):
            warnings.append(f"{s.site}: warning: set {s.qualified} changes no program's variant")
    return warnings


def _topological(axes: dict, constraints: dict[str, Constraint]) -> list[str]:
    """Constrained axes, each after the axes its condition reads; a cycle is an error."""
    order, state = [], {}

    def visit(name, chain):
        if state.get(name) == 2:
            return
        if state.get(name) == 1:
            loop = chain[chain.index(name):] + [name]
            raise ManifestError(f"cyclic constraints: {' -> '.join(loop)}", constraints[name].site)
        state[name] = 1
        for other, _ in constraints[name].requires:
            if other in constraints:
                visit(other, chain + [name])
        state[name] = 2
        order.append(name)

    for name in sorted(constraints):
        visit(name, [])
    return order


def _hint(name: str, known) -> str:
    close = difflib.get_close_matches(name, list(known), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


class ManifestSites:
    """file:line:col of tables and keys in the manifest's text (TOML parsers keep no positions)."""

    def __init__(self, path: str, text: str = ""):
        self.path = path
        self.lines = text.splitlines()

    def table(self, keys: tuple) -> Site:
        line = self._header(keys)
        return Site(self.path, line + 1 if line is not None else 1)

    def key(self, table: tuple, key: str, within: str | None = None) -> Site | None:
        """The key's line in ``[table]``, inside the inline table ``within = { ... }`` if given."""
        start = self._header(table)
        if start is None:
            return Site(self.path, 1)
        pattern = re.compile(rf'(^|[{{,\s])"?{re.escape(key)}"?\s*=')
        for n in range(start + 1, len(self.lines)):
            text = self.lines[n]
            if text.lstrip().startswith("["):
                break
            if within is not None and not re.match(rf'\s*"?{re.escape(within)}"?\s*=', text):
                continue
            body = text.split("=", 1)[1] if within is not None else text
            offset = len(text) - len(body)
            m = pattern.search(body)
            if m:
                return Site(self.path, n + 1, offset + m.end(1) + 1)
        return Site(self.path, start + 1)

    def _header(self, keys: tuple) -> int | None:
        if not keys:
            return None
        want = ".".join(keys)
        for n, text in enumerate(self.lines):
            m = re.match(r"\s*\[([^\[\]]+)\]", text)
            if m and m.group(1).replace('"', "").replace(" ", "") == want:
                return n
        return None
