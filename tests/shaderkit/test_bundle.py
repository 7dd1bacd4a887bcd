"""The bundle format round-trips: variant names, manifests, blobs + origin maps, whole bundles."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit import bundle
from shaderkit.build import IncrementalBuilder
from shaderkit.bundle import BundleError
from shaderkit.errors import ShaderkitError
from shaderkit.preprocess import Preprocessor
from shaderkit.variants import VariantKey, program_hash

SHADERS = Path(__file__).resolve().parents[2] / "shaders"
HASH = "ab" * 32

# -- variant names --------------------------------------------------------------------------------
AXES = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True) | st.sampled_from(["Aé", "_", "x1"])
VALUES = st.dictionaries(AXES, st.integers(-2**40, 2**40), max_size=8)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(VALUES, st.from_regex(r"[a-z_]{1,8}", fullmatch=True))
def test_variant_name_round_trips(values, program):
    text = bundle.variant_name(values)
    assert bundle.parse_variant_name(text) == values
    assert list(bundle.parse_variant_name(text)) == sorted(values)
    key = VariantKey.of(program, values)
    assert bundle.variant_name(key) == text                      # a key and its defines agree
    assert bundle.variant_key(program, text) == key


@settings(max_examples=500, deadline=None, derandomize=True)
@given(st.text(alphabet="AB_=,-019 x", max_size=16))
def test_variant_name_parse_accepts_only_what_it_writes(text):
    try:
        values = bundle.parse_variant_name(text)
    except BundleError:
        return
    assert bundle.variant_name(values) == text


@pytest.mark.parametrize("text, why", [
    ("A", "not axis=value"), ("A=", "not an integer"), ("=1", "not a macro name"),
    ("A=1,", "not axis=value"), (",A=1", "not axis=value"), ("A=1,,B=0", "not axis=value"),
    ("A=01", "not an integer"), ("A=+1", "not an integer"), ("A=-0", "not an integer"),
    ("A=1.0", "not an integer"), ("A=x", "not an integer"), ("A=\u0661", "not an integer"),
    ("1A=1", "not a macro name"), ("A B=1", "not a macro name"), (" A=1", "not a macro name"),
    ("A=1 ", "not an integer"), ("A=1,A=2", "given twice"), ("B=0,A=1", "out of order"),
    ("A=1=2", "not an integer"),
])
def test_malformed_variant_names_are_refused(text, why):
    with pytest.raises(BundleError, match=why) as info:
        bundle.parse_variant_name(text)
    assert isinstance(info.value, ShaderkitError) and isinstance(info.value, ValueError)
    assert repr(text) in str(info.value)          # names the offending text


@pytest.mark.parametrize("values", [{"1A": 1}, {"A=B": 1}, {"A": "1"}, {"A": True}, {"A": 1.0}])
def test_variant_name_refuses_what_it_could_not_read_back(values):
    with pytest.raises(BundleError):
        bundle.variant_name(values)
    with pytest.raises(BundleError, match="string"):
        bundle.parse_variant_name(None)


# -- manifests ------------------------------------------------------------------------------------
def _programs():
    return {"main": {"stages": {"fragment": "main.frag"}, "axes": {"A": {"values": [0, 1], "default": 0}},
                     "variants": {"A=0": {"gl330": {"program": "p0", "stages": {"fragment": HASH}}},
                                  "A=1": {"gl330": {"program": "p1", "stages": {"fragment": "cd" * 32}}}}}}


def test_manifest_writes_and_reads_back():
    doc = bundle.manifest_document(_programs(), ["gl330"], revision=3, epoch="e")
    data = bundle.manifest_bytes(doc)
    assert data == bundle.manifest_bytes(json.loads(data))             # key order does not matter
    assert data.endswith(b"}\n") and b'"format": "shaderkit-bundle/1"' in data
    back = bundle.read_manifest(data)
    assert back == doc and bundle.read_manifest(data.decode()) == doc
    assert bundle.text_hashes(back) == {HASH, "cd" * 32}
    assert bundle.text_hashes(back, ("es300",)) == set()
    assert [v for _, v, _ in bundle.variants(back, "gl330")] == ["A=0", "A=1"]


@pytest.mark.parametrize("edit, why", [
    (lambda d: d.update(format="shaderkit-bundle/2"), "format 'shaderkit-bundle/2'"),
    (lambda d: d.pop("format"), "not a shaderkit bundle manifest"),
    (lambda d: d.update(programs=[]), "'programs' is not an object"),
    (lambda d: d["programs"]["main"].pop("variants"), "programs.main: has no 'variants'"),
    (lambda d: d["programs"]["main"]["variants"].update({"A=1,A=1": {}}), "given twice"),
    (lambda d: d["programs"]["main"]["variants"]["A=0"]["gl330"]["stages"].update(fragment="x"),
     "64 hex digits"),
    (lambda d: d["programs"]["main"]["variants"]["A=0"].update(gl330=[]), "variant 'A=0' at gl330"),
])
def test_malformed_manifests_are_refused(edit, why):
    doc = bundle.manifest_document(_programs(), ["gl330"])
    edit(doc)
    with pytest.raises(BundleError, match=why):
        bundle.read_manifest(bundle.manifest_bytes(doc), "dist/manifest.json")
    with pytest.raises(BundleError, match="not JSON"):
        bundle.read_manifest(b"{", "dist/manifest.json")
    with pytest.raises(BundleError, match="not JSON"):
        bundle.read_manifest(b"\xff", "dist/manifest.json")


# -- blobs and origin maps -------------------------------------------------------------------------
INCLUDED = "// lib\nfloat lib_f(float x) {\n  return x * 2.0;\n}\n"
TOP = """\
#version 330
#include "lib.glsl"
#ifdef FOG
float fog = 1.0;
#endif
#line 100 2
void main() {
  float y = lib_f(MODE);
}
"""


@pytest.fixture(scope="module")
def units(tmp_path_factory) -> list:
    """Units of every kind of line: sources, includes, -D lines, #version, #line, an empty file."""
    root = tmp_path_factory.mktemp("src")
    (root / "lib.glsl").write_text(INCLUDED)
    (root / "top.frag").write_text(TOP)
    (root / "empty.frag").write_text("")
    pp = Preprocessor([str(root)])
    out = [(str(root), pp.preprocess(str(root / "top.frag"), defines={"FOG": "1", "MODE": "2.0"},
                                     target=t)) for t in ("gl330", None)]
    out += [(str(root), pp.preprocess(str(root / "empty.frag"), target=t)) for t in ("es300", None)]
    builder = IncrementalBuilder(str(SHADERS / "programs.toml"), variants="defaults")
    for build in builder.build().values():
        out += [(builder.manifest.root, u) for u in build.units.values()]
    return out


def _relative(located, root):
    path, line = located
    return (os.path.relpath(path, root) if os.path.isabs(path) else path), line


def test_blob_and_origin_map_give_back_the_same_unit(units):
    # a source's own #line is neutralised in the text (a comment), so no unit keeps a live one
    assert any("// #line 100 2" in u.text for _, u in units) and any(u.define_lines for _, u in units)
    for root, unit in units:
        origin = unit.to_origin_json(lambda p, root=root: os.path.relpath(p, root))
        data = bundle.origin_bytes(origin)
        assert bundle.origin_bytes(bundle.read_origin(data)) == data
        back = bundle.unit_from_blob(bundle.read_blob(unit.text_hash, unit.text.encode()), data)
        assert back.text == unit.text and back.text_hash == unit.text_hash
        assert back.canonical_hash == unit.canonical_hash
        assert back.defines == unit.defines and back.target == unit.target
        assert back.to_origin_json() == origin
        assert back.line_directives == unit.line_directives
        for line in range(len(unit.lines) + 3):
            for source in (None, 0, 2):
                assert back.locate(line, source) == _relative(unit.locate(line, source), root), line
        for path, lines in back.sources.items():       # the lines the text copied, and no others
            full = unit.sources[os.path.join(root, path)]
            assert all(got in ("", full[k]) for k, got in enumerate(lines))


def test_a_blob_without_origin_map_maps_to_itself(units):
    _, unit = units[0]
    back = bundle.unit_from_blob(unit.text, None)
    assert back.text_hash == unit.text_hash and back.version == 330
    assert back.locate(2) == ("<revision text>", 2) and back.locate(len(unit.lines) + 1)[0] == "<unknown>"


def test_program_hashes_survive_the_round_trip():
    builder = IncrementalBuilder(str(SHADERS / "programs.toml"), variants="defaults")
    for build in builder.build().values():
        back = {s: bundle.unit_from_blob(u.text, u.to_origin_json()) for s, u in build.units.items()}
        assert program_hash(back) == build.program_hash


@pytest.mark.parametrize("edit, why", [
    (lambda o: o.update(version=2), "version 2"),
    (lambda o: o.update(lines=o["lines"] + 1), "its runs cover"),
    (lambda o: o["runs"].pop(), "its runs cover|maps"),
    (lambda o: o["runs"][0].__setitem__(0, 2), "does not continue at output line 1"),
    (lambda o: o["runs"][0].__setitem__(2, 99), "does not continue"),
    (lambda o: o["runs"].append("x"), "'runs' is not a list"),
    (lambda o: o["instances"][0].__setitem__(0, 9), "'instances'"),
    (lambda o: o.update(files="a"), "'files'"),
    (lambda o: o.update(defines=[]), "'defines'"),
])
def test_malformed_origin_maps_are_refused(units, edit, why):
    _, unit = units[0]
    origin = json.loads(json.dumps(unit.to_origin_json()))
    edit(origin)
    with pytest.raises(BundleError, match=why):
        bundle.unit_from_blob(unit.text, bundle.origin_bytes(origin), "origins/x.json")


def test_torn_blobs_and_mismatched_origin_maps_are_refused(units):
    (_, unit), (_, other) = units[0], units[2]
    with pytest.raises(BundleError, match="does not hash to its name"):
        bundle.read_blob(unit.text_hash, unit.text.encode()[:-1])
    bad = b"\xff\xfe"
    with pytest.raises(BundleError, match="not UTF-8"):
        bundle.read_blob(hashlib.sha256(bad).hexdigest(), bad)
    with pytest.raises(BundleError, match="maps .* lines, its text has"):
        bundle.unit_from_blob(unit.text, other.to_origin_json())
    with pytest.raises(BundleError, match="not JSON"):
        bundle.read_origin(b"[", "origins/x.json")


# -- a whole bundle on disk -------------------------------------------------------------------------
def _tree(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_the_build_reads_back_as_written(tmp_path):
    builder = IncrementalBuilder(str(SHADERS / "programs.toml"), variants="defaults")
    builds = builder.build()
    counts = bundle.write_bundle(builds, builder.manifest, str(tmp_path / "dist"))
    back = bundle.read_bundle(str(tmp_path / "dist"))
    programs, units = bundle.bundle_document(builds, builder.manifest)
    assert back.manifest == bundle.manifest_document(programs, sorted(builder.manifest.targets))
    assert back.texts == {h: u.text for h, u in units.items()} and counts["blobs"] == len(units)
    root = builder.manifest.root
    assert back.origins == {h: u.to_origin_json(lambda p: os.path.relpath(p, root)) for h, u in units.items()}
    for (key, target), build in builds.items():
        entry = back.manifest["programs"][key.program]["variants"][bundle.variant_name(key)][target]
        assert bundle.variant_key(key.program, bundle.variant_name(key)) == key
        read = {s: back.unit(h) for s, h in entry["stages"].items()}
        assert program_hash(read) == entry["program"] == build.program_hash
        for stage, unit in build.units.items():
            assert read[stage].locate(3) == _relative(unit.locate(3), root)


def test_bundle_writes_are_byte_reproducible(tmp_path):
    outs = []
    for name in ("a", "b"):
        builder = IncrementalBuilder(str(SHADERS / "programs.toml"), variants="defaults")
        bundle.write_bundle(builder.build(), builder.manifest, str(tmp_path / name))
        outs.append(_tree(tmp_path / name))
    assert outs[0] == outs[1] and "manifest.json" in outs[0]
    again = bundle.write_bundle(builder.build(), builder.manifest, str(tmp_path / "b"))
    assert again["files_written"] == 0 and _tree(tmp_path / "b") == outs[1]
    back = bundle.read_bundle(str(tmp_path / "a"))     # and reading + writing gives the same bytes
    assert bundle.manifest_bytes(back.manifest) == outs[0]["manifest.json"]
    for h, origin in back.origins.items():
        assert bundle.origin_bytes(origin) == outs[0][bundle.origin_path(h)]
        assert back.texts[h].encode() == outs[0][bundle.blob_path(h)]


def test_a_bundle_missing_a_blob_is_refused(tmp_path):
    builder = IncrementalBuilder(str(SHADERS / "programs.toml"), variants="defaults")
    bundle.write_bundle(builder.build(), builder.manifest, str(tmp_path))
    victim = next((tmp_path / "blobs").iterdir())
    victim.unlink()
    with pytest.raises(BundleError, match=f"names blobs/{victim.name}, which is missing"):
        bundle.read_bundle(str(tmp_path))
    with pytest.raises(BundleError, match="no manifest.json"):
        bundle.read_bundle(str(tmp_path / "blobs"))
