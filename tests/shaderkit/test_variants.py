"""Manifest, variant matrix, effective axes, bundles and incremental rebuilds on real files."""

from __future__ import annotations

import hashlib
import os

import pytest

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
        builder = IncrementalBuilder(project / "programs.toml")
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
    builder = IncrementalBuilder(project / "programs.toml")
    builder.build()
    _edit(project / name, old, new)
    report = builder.rebuild([project / name])
    stage_texts = [r for r in report.re_resolved if "axis scan" not in r]
    assert len(stage_texts) == re_resolved, report.re_resolved
    assert len(report.recompile) == variants and len(report.programs) == programs, report.recompile
    assert all(name in reason for k, reason in report.reasons.items() if k in stage_texts)


def test_incremental_manifest_edit_rebuilds_only_changed_programs(project):
    builder = IncrementalBuilder(project / "programs.toml")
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


def test_cli_variants_build_and_check_all_variants(project, tmp_path_factory, capsys, gl_context,
                                                    glslang_validator):
    import json
    from cli import main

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
    builder = IncrementalBuilder(project / "programs.toml")
    builder.build()
    _edit(project / "lib/leaf.glsl", "return 0.5;", "return 0.75;")
    report = builder.rebuild([project / "lib/leaf.glsl"])
    assert not [r for r in report.re_resolved if "axis scan" in r]
    # now the leaf reads FOG: main.frag must see FOG, so its texts split by FOG
    _edit(project / "lib/leaf.glsl", "return 0.75;", "return 0.75 * float(FOG);")
    report = builder.rebuild([project / "lib/leaf.glsl"])
    assert "main.frag@gl330[] (axis scan)" in report.re_resolved  # the tree is rebuilt
    assert len(report.programs) == 2 * 3 * 2  # MODE x FOG per target
