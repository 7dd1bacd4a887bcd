"""Constraints, toggles and variant sets: semantics against brute force, bad input with file:line:col."""

from __future__ import annotations

import itertools
import random
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit.build import SetSelection, parse_selection, select_keys
from shaderkit.errors import ManifestError
from shaderkit.programs import load_manifest
from shaderkit.resources import bundled_manifest
from shaderkit.variants import VariantResolver

HEAD = """\
[axes.MODE]
values = [0, 1, 2]
default = 0

[axes.FIX]
values = [0, 1]
when = { MODE = [1, 2] }

[axes.DEEP]
values = [0, 1, 2]
when = { FIX = 1 }

[axes.OVERLAY]
values = [0, 1, 2]

[axes.OUTSIDE]
values = [0, 1]
when = { MODE = 2 }

[programs.main]
fragment = "main.frag"
axes = ["FIX", "DEEP", "OVERLAY"]
"""

SETS = """
[toggles]
OVERLAY = "all"

[sets.look.plain]
axes = { MODE = 1 }

[sets.look.fixed]
doc = "the fix on"
axes = { MODE = 1, FIX = 1 }

[sets.extra.deep]
axes = { DEEP = 2 }
"""


def _project(tmp_path, text):
    (tmp_path / "main.frag").write_text("out vec4 c;\nvoid main() { c = vec4(FIX + DEEP + OVERLAY); }\n")
    (tmp_path / "programs.toml").write_text(text)
    return tmp_path / "programs.toml"


@pytest.fixture
def manifest(tmp_path):
    return load_manifest(str(_project(tmp_path, HEAD + SETS)))


def test_constraints_normalise_in_dependency_order(manifest):
    scenes = manifest.scenes
    assert scenes.order.index("FIX") < scenes.order.index("DEEP")
    frame = {"MODE": 0, "FIX": 1, "DEEP": 2, "OVERLAY": 1, "OUTSIDE": 1}
    # MODE 0: FIX does not apply, so neither does DEEP, whose condition reads FIX
    assert scenes.normalize(frame) == {"MODE": 0, "FIX": 0, "DEEP": 0, "OVERLAY": 1, "OUTSIDE": 0}
    assert scenes.normalize({**frame, "MODE": 1}) == {**frame, "MODE": 1, "OUTSIDE": 0}


def test_a_program_key_is_a_variant_when_some_frame_extends_it(manifest):
    scenes = manifest.scenes
    assert scenes.first_conflict({"FIX": 1, "DEEP": 2}) is None        # MODE (outside) can be 1
    assert scenes.first_conflict({"FIX": 0, "DEEP": 1}).axis == "DEEP"
    assert scenes.first_conflict({"MODE": 0, "FIX": 1}).axis == "FIX"
    assert scenes.first_conflict({"FIX": 1, "OUTSIDE": 1}) is None     # MODE 2 meets both
    assert scenes.first_conflict({"MODE": 1, "OUTSIDE": 1}).axis == "OUTSIDE"


def test_a_request_for_a_non_variant_names_the_constraint(manifest):
    resolver = VariantResolver(manifest)
    program = manifest.programs["main"]
    with pytest.raises(ManifestError) as err:
        resolver.key(program, {"DEEP": 1})
    text = str(err.value)
    assert "main[DEEP=1,FIX=0,OVERLAY=0] is not a variant" in text
    line = HEAD.splitlines().index("when = { FIX = 1 }") + 1
    assert f"DEEP applies only when FIX = 1 (" in text and re.search(rf"programs.toml:{line}:1\)", text)
    assert err.value.site.line == line


def _brute_valid(manifest, program):
    """Program keys some full frame extends, the frame being valid axis by axis."""
    scenes, axes = manifest.scenes, manifest.axes
    names = [a.name for a in program.axes]
    outside = [a for a in axes if a not in names]
    frames = [dict(zip(list(axes), combo)) for combo in itertools.product(*(a.values for a in axes.values()))]
    valid = [f for f in frames if all(f[x] == axes[x].default or c.holds(f) for x, c in scenes.constraints.items())]
    assert outside is not None
    return sorted({tuple(f[n] for n in names) for f in valid})


def test_the_full_matrix_is_the_constraint_valid_keys(manifest):
    program = manifest.programs["main"]
    names = [a.name for a in program.axes]
    keys = sorted(tuple(k[n] for n in names) for k in manifest.scenes.valid_keys(list(program.axes)))
    assert keys == _brute_valid(manifest, program)
    assert manifest.scenes.count_valid(list(program.axes)) == len(keys) == 1 * 3 + 3 * 3  # FIX 0: DEEP 0 only


def _brute_reach(manifest, program, sets):
    scenes = manifest.scenes
    defaults = {a.name: a.default for a in manifest.axes.values()}
    groups = {}
    for s in sets:
        groups.setdefault(s.group, []).append(s)
    out = set()
    for choice in itertools.product(*([None] + g for g in groups.values())):
        for combo in itertools.product(*scenes.toggles.values()):
            frame = dict(defaults)
            for s in choice:
                frame.update(dict(s.values) if s else {})
            frame.update(zip(scenes.toggles, combo))
            frame = scenes.normalize(frame)
            out.add(tuple(frame[a.name] for a in program.axes))
    return sorted(out)


def test_sets_reach_one_set_per_group_times_the_toggles(manifest):
    program = manifest.programs["main"]
    names = [a.name for a in program.axes]
    reach = manifest.scenes.reachable(list(program.axes))
    assert [tuple(k[n] for n in names) for k in reach] == _brute_reach(manifest, program, list(manifest.scenes.sets.values()))
    # FIX x DEEP: (0,0) none/plain, (1,0) fixed, (1,2) fixed+deep; deep alone loses DEEP (FIX 0)
    assert sorted({(k["FIX"], k["DEEP"]) for k in reach}) == [(0, 0), (1, 0), (1, 2)]
    assert len(reach) == 3 * 3


def test_set_selection_by_name_and_its_errors(manifest):
    resolver = VariantResolver(manifest)
    program = manifest.programs["main"]
    keys = select_keys(resolver, program, SetSelection(("look.fixed",)))
    assert {(k.defines["FIX"], k.defines["DEEP"]) for k in keys} == {(0, 0), (1, 0)}
    assert select_keys(resolver, program, SetSelection(("fixed", "deep"))) == select_keys(resolver, program, "used")
    with pytest.raises(ManifestError, match=r"unknown variant set 'fixd' \(did you mean fixed\?\)"):
        manifest.scenes.select(["fixd"])
    assert len(select_keys(resolver, program, "all")) == manifest.scenes.count_valid(list(program.axes))
    assert select_keys(resolver, program, "defaults") == [resolver.key(program)]


def test_selection_words(tmp_path):
    assert parse_selection("used") == "used" and parse_selection("all") == "all"
    assert parse_selection("a.b, c") == SetSelection(("a.b", "c"))
    path = tmp_path / "req.json"
    path.write_text('[{"program": "main", "defines": {}}]')
    assert parse_selection(str(path)) == [{"program": "main", "defines": {}}]


BAD = [
    # (text added to HEAD or replacing SETS, message regex, the line it points at (text or None))
    ("[sets.look.a]\naxes = { MOOD = 1 }\n", r"sets.look.a: unknown axis MOOD \(did you mean MODE\?\)", "axes = { MOOD = 1 }"),
    ("[sets.look.a]\naxes = { MODE = 7 }\n", r"7 is not one of MODE's values \[0, 1, 2\]", "axes = { MODE = 7 }"),
    ("[sets.look.a]\ndoc = \"x\"\n", r"sets.look.a is empty", "[sets.look.a]"),
    ("[sets.look.a]\naxes = { FIX = 1, MODE = 0 }\n", r"sets.look.a is not a variant: FIX applies only when MODE in \[1, 2\]",
     "[sets.look.a]"),
    ("[toggles]\nOVERLAY = \"all\"\n[sets.look.a]\naxes = { OVERLAY = 1 }\n", r"OVERLAY is a toggle", "axes = { OVERLAY = 1 }"),
    ("[sets.a.x]\naxes = { MODE = 1 }\n[sets.b.y]\naxes = { MODE = 2 }\n", r"MODE is assigned by group a too",
     "axes = { MODE = 2 }"),
    ("[toggles]\nOVERLAYS = \"all\"\n", r"toggles: unknown axis OVERLAYS \(did you mean OVERLAY\?\)", "OVERLAYS = \"all\""),
    ("[sets.look.a]\naxes = { MODE = [1, 2] }\n", r"MODE takes one value", "axes = { MODE = [1, 2] }"),
]


@pytest.mark.parametrize("extra, message, line_text", BAD)
def test_bad_sets_are_errors_with_file_line_col(tmp_path, extra, message, line_text):
    text = HEAD + extra
    with pytest.raises(ManifestError, match=message) as err:
        load_manifest(str(_project(tmp_path, text)))
    assert err.value.site.path.endswith("programs.toml")
    assert err.value.site.line == text.splitlines().index(line_text) + 1


def test_constraint_errors(tmp_path):
    cyclic = HEAD.replace("[axes.MODE]\nvalues = [0, 1, 2]\ndefault = 0\n",
                          "[axes.MODE]\nvalues = [0, 1, 2]\ndefault = 0\nwhen = { DEEP = 1 }\n")
    with pytest.raises(ManifestError, match=r"cyclic constraints: (\w+ -> ){3}\w+"):
        load_manifest(str(_project(tmp_path, cyclic)))
    contradictory = HEAD + "\n[axes.BOTH]\nvalues = [0, 1]\nwhen = { FIX = 1, MODE = 0 }\n"
    with pytest.raises(ManifestError, match=r"contradictory constraints: BOTH can never leave its default") as err:
        load_manifest(str(_project(tmp_path, contradictory)))
    assert err.value.site.line == contradictory.splitlines().index("when = { FIX = 1, MODE = 0 }") + 1
    unknown = HEAD.replace("when = { FIX = 1 }", "when = { FXI = 1 }")
    with pytest.raises(ManifestError, match=r"axes.DEEP.when: unknown axis FXI \(did you mean FIX\?\)") as err:
        load_manifest(str(_project(tmp_path, unknown)))
    assert err.value.site.column == unknown.splitlines()[err.value.site.line - 1].index("FXI") + 1
    own = HEAD.replace("when = { FIX = 1 }", "when = { DEEP = 1 }")
    with pytest.raises(ManifestError, match="names the axis itself"):
        load_manifest(str(_project(tmp_path, own)))


def test_a_set_no_program_can_use_is_a_warning(tmp_path):
    text = HEAD + "\n[sets.look.outside]\naxes = { MODE = 2, OUTSIDE = 1 }\n"
    manifest = load_manifest(str(_project(tmp_path, text)))
    [warning] = manifest.scenes.warnings
    assert "set look.outside changes no program's variant" in warning
    assert re.match(rf".*programs.toml:{text.splitlines().index('[sets.look.outside]') + 1}: warning", warning)


@st.composite
def _random_models(draw):
    """Small random axis sets with random acyclic constraints (each reads earlier axes only)."""
    n = draw(st.integers(2, 5))
    lines, names = [], [f"A{k}" for k in range(n)]
    for k, name in enumerate(names):
        size = draw(st.integers(1, 3))
        lines.append(f"[axes.{name}]\nvalues = {list(range(size))}\ndefault = 0")
        earlier = names[:k]
        if earlier and size > 1 and draw(st.booleans()):
            reads = draw(st.lists(st.sampled_from(earlier), min_size=1, max_size=2, unique=True))
            lines.append("when = { " + ", ".join(f"{r} = 0" for r in reads) + " }")
    in_program = draw(st.lists(st.sampled_from(names), min_size=1, unique=True))
    lines.append(f'[programs.p]\nfragment = "main.frag"\naxes = {in_program!r}'.replace("'", '"'))
    return "\n".join(lines) + "\n"


@settings(max_examples=60, deadline=None)
@given(text=_random_models())
def test_the_full_matrix_matches_brute_force_on_random_models(tmp_path_factory, text):
    try:
        manifest = load_manifest(str(_project(tmp_path_factory.mktemp("m"), text)))
    except ManifestError as err:  # "when = { X = 0 }" on a default-0 axis can contradict: fine
        assert "contradictory" in str(err)
        return
    program = manifest.programs["p"]
    names = [a.name for a in program.axes]
    got = sorted(tuple(k[n] for n in names) for k in manifest.scenes.valid_keys(list(program.axes)))
    assert got == _brute_valid(manifest, program)
    assert manifest.scenes.count_valid(list(program.axes)) == len(got)


def test_the_projects_constraints_never_hide_a_program():
    """Soundness: where a constraint fails, its axis changes no program (so normalising is free)."""
    manifest = load_manifest(str(bundled_manifest()))
    resolver = VariantResolver(manifest)
    scenes = manifest.scenes
    rng = random.Random(7)
    checked = 0
    for program in manifest.programs.values():
        names = {a.name for a in program.axes}
        constrained = [x for x in scenes.order if x in names]
        for _ in range(20 if constrained else 0):
            raw = {a.name: rng.choice(a.values) for a in program.axes}
            # outside axes are free: only the constraints' atoms on the program's own axes can fail
            norm = dict(raw)
            for x in constrained:
                atoms = [(a, v) for a, v in scenes.constraints[x].requires if a in names]
                if norm[x] != manifest.axes[x].default and not all(norm[a] in v for a, v in atoms):
                    norm[x] = manifest.axes[x].default
            for target in manifest.targets:
                keys = [resolver.key(program, norm)]
                raw_key = type(keys[0]).of(program.name, raw)   # bypasses the request check
                assert resolver.resolve(raw_key, target).program_hash == \
                    resolver.resolve(keys[0], target).program_hash, (program.name, raw, norm)
                checked += 1
    assert checked >= 100


def test_the_project_declares_what_the_renderer_draws():
    manifest = load_manifest(str(bundled_manifest()))
    scenes = manifest.scenes
    assert scenes.warnings == []
    assert {s.qualified for s in scenes.sets.values()} >= {
        "ssao.original", "ssao.fixed", "ssao.horizon", "shadows.original", "shadows.fixed",
        "shadows.raymarch", "height_lines.original", "height_lines.true"}
    compose = manifest.programs["compose"]
    full = scenes.count_valid(list(compose.axes))
    reach = scenes.reachable(list(compose.axes))
    assert len(reach) < full / 20 < 1000
