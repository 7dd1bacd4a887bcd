"""The edit path: a spliced Unit equals a fresh walk after a code-only edit (property test)."""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit.preprocess import Preprocessor
from shaderkit.source import SourceCache
from shaderkit.splice import same_structure, splice_unit

LEAF_CODE = ["float leaf_a = 1.0;", "// a comment", "", "/* a block\n   comment */ float leaf_b;",
             "vec2 leaf_c(vec2 p) {\n    return p * 2.0;\n}", "float leaf_d = FOG;"]
TOP = ('#version 330\n#include "leaf.glsl"\n#if FOG\nfloat fog = leaf_a;\n#elif MODE\nfloat m;\n#else\n'
       '#include "leaf.glsl"\n#endif\nout vec4 c;\nvoid main() { c = vec4(leaf_a); }\n')


def leaf(parts: list[str], guard: bool) -> str:
    body = "\n".join(parts) + "\n"
    directives = "#define LEAF_MACRO 1\n#if LEAF_MACRO\nfloat inside_if;\n#endif\n"
    text = body + directives + body
    return f"#ifndef LEAF_H\n#define LEAF_H\n{text}#endif\n" if guard else "#pragma once\n" + text


def _fresh(root, defines):
    pp = Preprocessor([str(root)], cache=SourceCache())
    return pp.preprocess(str(root / "top.frag"), defines=defines, target="gl330", unknown=["MODE"])


def _same(a, b):
    assert a.text == b.text
    assert a.origin_map.to_json() == b.origin_map.to_json()
    assert a.files == b.files and a.define_lines == b.define_lines
    assert {p: list(v) for p, v in a.sources.items()} == {p: list(v) for p, v in b.sources.items()}
    assert a.canonical_hash == b.canonical_hash


@settings(max_examples=60, deadline=None)
@given(before=st.lists(st.sampled_from(LEAF_CODE), min_size=1, max_size=5),
       after=st.lists(st.sampled_from(LEAF_CODE), min_size=1, max_size=5),
       guard=st.booleans(), fog=st.sampled_from(["0", "1"]))
def test_a_spliced_unit_equals_a_fresh_walk(tmp_path_factory, before, after, guard, fog):
    root = tmp_path_factory.mktemp("p")
    (root / "top.frag").write_text(TOP)
    (root / "leaf.glsl").write_text(leaf(before, guard))
    pp = Preprocessor([str(root)])
    old_unit = pp.preprocess(str(root / "top.frag"), defines={"FOG": fog}, target="gl330", unknown=["MODE"])
    path = os.path.realpath(root / "leaf.glsl")
    old_scan = pp.cache.get(path)
    (root / "leaf.glsl").write_text(leaf(after, guard))
    pp.cache.invalidate(path)
    new_scan = pp.cache.get(path)
    fresh = _fresh(root, {"FOG": fog})
    if not same_structure(old_scan, new_scan):
        return
    spliced = splice_unit(old_unit, path, old_scan, new_scan)
    assert spliced is not None
    _same(spliced, fresh)


def test_splice_declines_what_it_cannot_be_sure_of(tmp_path):
    (tmp_path / "top.frag").write_text('#version 330\n#include "leaf.glsl"\n')
    (tmp_path / "leaf.glsl").write_text("int a = __LINE__;\n")
    pp = Preprocessor([str(tmp_path)])
    unit = pp.preprocess(str(tmp_path / "top.frag"))
    path = os.path.realpath(tmp_path / "leaf.glsl")
    scan = pp.cache.get(path)
    assert splice_unit(unit, path, scan, scan) is None            # __LINE__ depends on positions
    (tmp_path / "other.glsl").write_text("#if 1\nint b;\n#endif\n")
    other = pp.cache.get(os.path.realpath(tmp_path / "other.glsl"))
    assert not same_structure(scan, other)


def _whole(unit):
    """The whole-text passes, on a copy without the pieces' cached values."""
    from shaderkit.unit import Unit

    fresh = Unit(**{f: getattr(unit, f) for f in ("text", "origin_map", "path", "target", "version", "es",
                                                   "defines", "files", "tested", "sources", "line_directives",
                                                   "define_lines", "probes", "decided")})
    return fresh.canonical_text, fresh.used_identifiers


@pytest.mark.slow
def test_identity_from_run_pieces_equals_the_whole_text_passes(tmp_path):
    """Every stage text of the project's reachable variants, and texts with comments and
    continuations across lines: the pieces give the whole-text result or decline."""
    from shaderkit.build import IncrementalBuilder
    from shaderkit.pieces import RunPieces
    from shaderkit.resources import bundled_manifest

    builder = IncrementalBuilder(str(bundled_manifest()), variants="used")
    units = {id(u): u for b in builder.build().values() for u in b.units.values()}.values()
    (tmp_path / "lib.glsl").write_text("float a; /* open\n close */ float b;\n#define M(x) \\\n  (x + 1)\n")
    (tmp_path / "top.frag").write_text('#version 330\n#include "lib.glsl"\n/* x */ int c = M(2);\n')
    extra = [Preprocessor([str(tmp_path)]).preprocess(str(tmp_path / "top.frag"), defines={"Q": "1"})]
    applied = 0
    for unit in [*units, *extra]:
        pieces = RunPieces()
        got = pieces.apply(_copy := type(unit)(**{k: v for k, v in unit.__dict__.items()
                                                   if k in unit.__dataclass_fields__}))
        if got:
            applied += 1
            assert (_copy.canonical_text, _copy.used_identifiers) == _whole(unit)
    assert applied >= len(units) * 0.9


@settings(max_examples=30, deadline=None)
@given(before=st.lists(st.sampled_from(LEAF_CODE), min_size=1, max_size=4),
       edits=st.lists(st.lists(st.sampled_from(LEAF_CODE), min_size=1, max_size=4), min_size=1, max_size=3),
       guard=st.booleans())
def test_the_preprocessors_edit_path_equals_a_fresh_walk(tmp_path_factory, before, edits, guard):
    """Preprocessor.preprocess after edits (code-only or not): always what a fresh walk gives."""
    root = tmp_path_factory.mktemp("p")
    (root / "top.frag").write_text(TOP)
    (root / "leaf.glsl").write_text(leaf(before, guard))
    pp = Preprocessor([str(root)])
    pp.preprocess(str(root / "top.frag"), defines={"FOG": "1"}, target="gl330", unknown=["MODE"])
    for k, after in enumerate(edits):
        text = leaf(after, guard) if k % 2 == 0 else leaf(after, guard).replace("#if LEAF_MACRO", "#if !LEAF_MACRO")
        (root / "leaf.glsl").write_text(text)
        os.utime(root / "leaf.glsl", ns=(k + 10**18, k + 10**18))   # a new stat even within a tick
        got = pp.preprocess(str(root / "top.frag"), defines={"FOG": "1"}, target="gl330", unknown=["MODE"])
        _same(got, _fresh(root, {"FOG": "1"}))
