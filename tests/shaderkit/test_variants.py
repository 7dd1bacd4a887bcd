"""Manifest, variant matrix, effective axes, bundles and incremental rebuilds on real files."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit.build import IncrementalBuilder, write_bundle
from shaderkit.errors import PreprocessError
from shaderkit.programs import ManifestError, load_manifest
from shaderkit.variants import VariantResolver, analyse_program

MANIFEST = """\
targets = ["gl330", "es300"]

[axes.MODE]
values = [0, 1, 2]
default = 0

[axes.FOG]
values = [0, 1]

[axes.UNUSED]
values = [0, 1, 2, 3]

[programs.main]
vertex = "main.vert"
fragment = "main.frag"
axes = ["MODE", "FOG", "UNUSED"]

[programs.other]
fragment = "other.frag"
axes = ["FOG"]
"""

SOURCES = {
    "main.vert": "void main() { gl_Position = vec4(0.0); }\n",
    "main.frag": ('#ifdef GL_ES\nprecision highp float;\n#endif\n#include "lib/leaf.glsl"\n'
                  "out vec4 color;\nvoid main() {\n#if MODE == 1\n    color = vec4(leaf());\n"
                  "#elif MODE == 2\n    color = vec4(2.0);\n#else\n    color = vec4(0.0);\n#endif\n}\n"),
    "lib/leaf.glsl": "#pragma once\n// leaf\nfloat leaf() { return 0.5; }\n#if 0\nfloat dead() { return 1.0; }\n#endif\n",
    "other.frag": ('#ifdef GL_ES\nprecision highp float;\n#endif\nout vec4 color;\n'
                   "void main() {\n#if FOG\n    color = vec4(1.0);\n#else\n    color = vec4(0.5);\n#endif\n}\n"),
}


@pytest.fixture
def project(tmp_path):
    for name, text in {**SOURCES, "programs.toml": MANIFEST}.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    return tmp_path


def test_counts_effective_and_dead_axes(project):
    manifest = load_manifest(project / "programs.toml")
    resolver = VariantResolver(manifest)
    main = analyse_program(resolver, manifest.programs["main"])
    assert main.requested == 3 * 2 * 4 * 2
    assert main.unique == 3 * 2 and main.effective == ["MODE"] and main.dead == ["FOG", "UNUSED"]
    other = analyse_program(resolver, manifest.programs["other"])
    assert (other.requested, other.unique, other.effective) == (4, 4, ["FOG"])
    # main.vert sees no axis, main.frag only MODE: 2 + 6 preprocess runs, not 2 x 48
    assert len([l for l in resolver.log if l.startswith("main.") and "axis scan" not in l]) == 2 + 6
    # the tree's inner nodes: main.frag and other.frag each branch once (on MODE, on FOG)
    assert len([l for l in resolver.log if "axis scan" in l]) == 2 * 2


def test_untested_define_does_not_change_the_hash(project):
    manifest = load_manifest(project / "programs.toml")
    resolver = VariantResolver(manifest)
    prog = manifest.programs["main"]
    a = resolver.resolve(resolver.key(prog, {"MODE": 1, "UNUSED": 0}), "gl330")
    b = resolver.resolve(resolver.key(prog, {"MODE": 1, "UNUSED": 3, "FOG": 1}), "gl330")
    assert a.program_hash == b.program_hash and a.units["fragment"] is b.units["fragment"]
    # MODE only decided conditionals: the text carries no #define the driver could see
    assert "color = vec4(leaf());" in a.units["fragment"].text and "MODE" not in a.units["fragment"].text
    assert "UNUSED" not in a.units["fragment"].text


def test_strict_defines(project):
    manifest = load_manifest(project / "programs.toml")
    resolver = VariantResolver(manifest)
    with pytest.raises(ManifestError, match="did you mean MODE"):
        resolver.key(manifest.programs["main"], {"MOD": 1})
    with pytest.raises(ManifestError, match="not one of its values"):
        resolver.key(manifest.programs["main"], {"MODE": 7})
    with pytest.raises(ManifestError, match="has no axis MODE"):
        resolver.key(manifest.programs["other"], {"MODE": 1})


def test_es_undefined_if_name_is_reported_before_any_driver(project):
    (project / "other.frag").write_text("#if SHADOWS\nfloat s;\n#endif\nvoid main() {}\n")
    manifest = load_manifest(project / "programs.toml")
    resolver = VariantResolver(manifest)
    key = resolver.key(manifest.programs["other"])
    resolver.resolve(key, "gl330")  # desktop: undefined counts as 0
    with pytest.raises(PreprocessError, match="SHADOWS"):
        resolver.resolve(key, "es300")


@pytest.mark.parametrize("text,match", [
    ("[programs.a]\nvertex = \n", r"programs.toml:2:\d+"),
    ("[programs.a]\nvertex = \"main.vert\"\n[programs.a]\nfragment = \"main.frag\"\n", r"programs.toml:3"),
    ("[programs.a]\nvertex = \"nope.vert\"\n", "no such stage file"),
    ("[programs.a]\nvertex = \"main.vert\"\naxes = [\"MODEE\"]\n", "unknown axis MODEE"),
    ("[axes.X]\nvalues = [\"a\"]\n", "list of integers"),
    ("[axes.X]\nvalues = [0, 1]\ndefault = 2\n", "default must be one of"),
    ("[axes.GL_X]\nvalues = [0]\n", "reserved"),
    ("[programs.a]\nvertex = 3\n", "must be a file name"),
    ("[programs.a]\nshader = \"main.vert\"\n", "unknown key"),
])
def test_bad_manifests(project, text, match):
    (project / "programs.toml").write_text(text)
    with pytest.raises(ManifestError, match=match):
        load_manifest(project / "programs.toml")


def _tree_digest(folder) -> dict:
    out = {}
    for dirpath, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(dirpath, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def test_bundle_is_reproducible_and_deduplicated(project, tmp_path_factory):
    outs = []
    for _ in range(2):
        builder = IncrementalBuilder(project / "programs.toml", variants="all")
        out = tmp_path_factory.mktemp("dist")
        counts = write_bundle(builder.build(), builder.manifest, str(out))
        outs.append(_tree_digest(out))
    assert outs[0] == outs[1]
    # main: 1 vertex text per target + 3 fragment texts per target; other: 2 per target
    assert counts["blobs"] == 2 * (1 + 3 + 2) and counts["variants"] == (24 + 2) * 2
    assert "manifest.json" in outs[0]


def _edit(path, old, new):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


@pytest.mark.parametrize("name,old,new,re_resolved,variants,programs", [
    # a leaf include used only by main.frag, live code: its 3 fragment texts per target change
    # (every one contains leaf()), so main's 6 programs serve 48 variant keys
    ("lib/leaf.glsl", "0.5", "0.25", 6, 48, 6),
    ("lib/leaf.glsl", "// leaf", "// leaf, edited", 6, 0, 0),       # comment only
    ("lib/leaf.glsl", "1.0; }", "3.0; }", 6, 0, 0),                 # inside '#if 0'
    ("other.frag", "vec4(0.5)", "vec4(0.75)", 4, 2, 2),             # a stage file: only FOG=0 changes
])
def test_incremental_rebuild_touches_only_dependants(project, name, old, new, re_resolved,
                                                     variants, programs):
    builder = IncrementalBuilder(project / "programs.toml", variants="all")
    builder.build()
    _edit(project / name, old, new)
    report = builder.rebuild([project / name])
    stage_texts = [r for r in report.re_resolved if "axis scan" not in r]
    assert len(stage_texts) == re_resolved, report.re_resolved
    assert len(report.recompile) == variants and len(report.programs) == programs, report.recompile
    assert all(name in reason for k, reason in report.reasons.items() if k in stage_texts)


def test_incremental_manifest_edit_rebuilds_only_changed_programs(project):
    builder = IncrementalBuilder(project / "programs.toml", variants="all")
    builder.build()
    _edit(project / "programs.toml", "[axes.FOG]\nvalues = [0, 1]", "[axes.FOG]\nvalues = [0, 1, 2]")
    report = builder.rebuild([project / "programs.toml"])
    assert report.manifest_reloaded
    # both programs have FOG; main's texts do not see it: only other.frag gains FOG=2
    assert [l for l in report.re_resolved if "axis scan" not in l] == ["other.frag@es300[FOG=2]",
                                                                       "other.frag@gl330[FOG=2]"]
    # main's new FOG=2 keys reuse compiled programs; other[FOG=2] resolves '#if FOG' like FOG=1,
    # so its text is new but its canonical text (and program) is FOG=1's: nothing to compile
    assert report.recompile == [] and len(builder.builds) == 2 * (3 * 3 * 4 + 3)


@pytest.mark.slow
def test_cli_variants_build_and_check_all_variants(project, tmp_path_factory, capsys, gl_context,
                                                    glslang_validator):
    import json

    from shaderkit.cli import main

    assert main(["variants", "--root", str(project), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["programs"]["main"]["requested"] == 48 and out["programs"]["main"]["unique"] == 6
    assert out["programs"]["main"]["dead"] == ["FOG", "UNUSED"]
    dist = tmp_path_factory.mktemp("dist")
    assert main(["build", "--root", str(project), "--out", str(dist), "--variants", "defaults"]) == 0
    bundle = json.loads((dist / "manifest.json").read_text())
    assert sorted(bundle["programs"]) == ["main", "other"]
    assert main(["check", "--root", str(project), "--variants", "all", "--jobs", "2"]) == 0
    capsys.readouterr()
    _edit(project / "lib/leaf.glsl", "return 0.5;", "return undefined_thing;")
    assert main(["check", "--root", str(project), "--variants", "all", "--format", "json"]) == 1
    diags = json.loads(capsys.readouterr().out)
    assert {(os.path.basename(d["path"]), d["line"]) for d in diags if d["path"]} >= {("leaf.glsl", 3)}


def test_code_only_edit_keeps_axis_scans_but_a_new_axis_use_does_not(project):
    builder = IncrementalBuilder(project / "programs.toml", variants="all")
    builder.build()
    _edit(project / "lib/leaf.glsl", "return 0.5;", "return 0.75;")
    report = builder.rebuild([project / "lib/leaf.glsl"])
    assert not [r for r in report.re_resolved if "axis scan" in r]
    # now the leaf reads FOG: main.frag must see FOG, so its texts split by FOG
    _edit(project / "lib/leaf.glsl", "return 0.75;", "return 0.75 * float(FOG);")
    report = builder.rebuild([project / "lib/leaf.glsl"])
    assert "main.frag@gl330[] (axis scan)" in report.re_resolved  # the tree is rebuilt
    assert len(report.programs) == 2 * 3 * 2  # MODE x FOG per target


# -- analyse_program against its definition ---------------------------------------------

def _report_by_keys(resolver, program, targets) -> dict:
    """The report by definition: every key resolved; an axis is effective iff two keys that
    differ only in it give different programs."""
    names = [a.name for a in program.axes]
    keys = resolver.all_keys(program)
    programs, texts, effective, per_target = set(), set(), set(), {}
    for target in targets:
        hashes = {}
        for key in keys:
            build = resolver.resolve(key, target)
            hashes[key.values] = build.program_hash
            texts |= {(stage, unit.canonical_hash) for stage, unit in build.units.items()}
        programs |= {(target, h) for h in hashes.values()}
        per_target[target] = {"requested": len(keys), "unique": len(set(hashes.values()))}
        for name in names:
            others = {}
            for values, h in hashes.items():
                others.setdefault(tuple(kv for kv in values if kv[0] != name), set()).add(h)
            if any(len(hs) > 1 for hs in others.values()):
                effective.add(name)
    return {"requested": len(keys) * len(targets), "unique": len(programs), "unique_texts": len(texts),
            "effective": [n for n in names if n in effective],
            "dead": [n for n in names if n not in effective], "per_target": per_target}


TESTED = ("A", "B", "C")   # axes the sources test; DEAD is declared but never tested
BODIES = ["float f{k};", "int i{k} = {axis};", "#define Q{k} {axis}", ""]


@st.composite
def projects(draw) -> dict:
    """Random axis values (one axis may apply to gl330 only); files with nested conditionals
    on their own subsets of the axes, which they use in code or only in conditions; two
    programs with their own axis orders, stages that may share a file, and an include-once
    file included from both stage files."""
    gl_only = draw(st.sampled_from(TESTED + (None,)))

    def test(axis):
        v = draw(st.integers(0, 3))
        text = draw(st.sampled_from([f"{axis} == {v}", f"{axis} > {v}", f"!{axis}", axis]))
        return f"(defined({axis}) && {text})" if axis == gl_only else text  # es300: undefined

    def condition(axes):
        tests = [test(a) for a in draw(st.lists(st.sampled_from(axes), min_size=1, max_size=2))]
        return draw(st.sampled_from([" || ", " && "])).join(tests)

    def block(k, depth, axes, bodies):
        if depth < 2 and draw(st.booleans()):
            inner = [line for j in range(draw(st.integers(1, 2)))
                     for line in block(f"{k}_{j}", depth + 1, axes, bodies)]
        else:
            inner = [draw(st.sampled_from(bodies)).format(k=k, axis=draw(st.sampled_from(axes)))]
        lines = [f"#if {condition(axes)}", *inner]
        if draw(st.booleans()):
            lines += [f"#elif {condition(axes)}", f"float e{k};"]
        if draw(st.booleans()):
            lines += ["#else", f"float o{k};"]
        return lines + ["#endif"]

    def source(prefix, tail, bodies):
        axes = draw(st.lists(st.sampled_from(TESTED), min_size=1, max_size=3, unique=True))
        blocks = [line for k in range(draw(st.integers(1, 4)))
                  for line in block(f"{prefix}{k}", 0, axes, bodies)]
        return "\n".join(blocks + [tail]) + "\n"

    stage_bodies = BODIES + ['#include "lib.glsl"']
    files = {"s0.glsl": source("s0_", "void main() {}", stage_bodies),
             "s1.glsl": source("s1_", "void main() {}", stage_bodies),
             "lib.glsl": "#pragma once\n" + source("lib_", "float lib() { return 1.0; }", BODIES)}
    manifest = []
    for axis in TESTED + ("DEAD",):
        values = draw(st.lists(st.integers(0, 3), min_size=1, max_size=3, unique=True))
        manifest += [f"[axes.{axis}]", f"values = {values}"]
        if axis == gl_only:
            manifest.append('targets = ["gl330"]')
    stage_file = st.sampled_from(["s0.glsl", "s1.glsl"])
    for name, stages in (("p", ("vertex", "fragment")), ("q", ("fragment",))):
        axes = draw(st.permutations(TESTED + ("DEAD",)))
        manifest += [f"[programs.{name}]", *(f'{stage} = "{draw(stage_file)}"' for stage in stages),
                     "axes = [" + ", ".join(f'"{a}"' for a in axes) + "]"]
    files["programs.toml"] = "\n".join(manifest) + "\n"
    return files


@pytest.mark.slow
@settings(max_examples=80, deadline=None, derandomize=True)
@given(projects())
def test_analysis_equals_the_report_by_keys(files):
    with tempfile.TemporaryDirectory() as tmp:
        for name, text in files.items():
            Path(tmp, name).write_text(text)
        manifest = load_manifest(Path(tmp, "programs.toml"))
        resolver = VariantResolver(manifest)  # shared by both programs, as in cli.py variants
        for program in manifest.programs.values():
            expected = _report_by_keys(VariantResolver(manifest), program, manifest.targets)
            assert analyse_program(resolver, program).as_json() == expected, files


PROJECT_MANIFEST = Path(__file__).resolve().parents[2] / "shaders" / "programs.toml"


def test_compose_analysis_follows_the_tree_not_the_keys():
    # compose's whole matrix has tens of thousands of distinct stage texts (minutes to scan);
    # this slice (the other axes keep the files' defaults) has axes that matter only under
    # CSM_ENABLED or SHADOW_RAYMARCH, which it leaves off: they multiply keys, not work
    project = load_manifest(PROJECT_MANIFEST)
    compose = project.programs["compose"]
    kept = ("OVERLAY_MODE", "OVERLAY_POSTSHADING", "SHADOW_CASCADES", "HEIGHT_LINES", "CSM_FAR_FIX",
            "CSM_HORIZON_FIX", "SHADOW_RAY_STEPS")
    sliced = dataclasses.replace(compose, name="sliced",
                                 axes=tuple(a for a in compose.axes if a.name in kept))
    with_bias_fix = dataclasses.replace(sliced, name="with_bias_fix",
                                        axes=sliced.axes + (project.axes["CSM_BIAS_FIX"],))
    manifest = dataclasses.replace(project, programs={"sliced": sliced, "with_bias_fix": with_bias_fix})
    scans = []
    for program in (sliced, with_bias_fix):
        resolver = VariantResolver(manifest)
        report = analyse_program(resolver, program)
        keys = math.prod(len(a.values) for a in program.axes)
        assert report.effective == ["OVERLAY_MODE", "OVERLAY_POSTSHADING", "HEIGHT_LINES"]
        assert len(resolver.log) * 20 < keys * len(manifest.targets)
        scans.append(len(resolver.log))
    assert scans[0] == scans[1]  # twice the keys, the same preprocess runs
    assert report.as_json() == _report_by_keys(VariantResolver(manifest), with_bias_fix, manifest.targets)
