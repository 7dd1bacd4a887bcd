"""The variant tree (visible axes, decided axes without defines, shared equivalent subtrees)
gives every key the program that preprocessing with all its defines gives: random sources."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shaderkit import Preprocessor
from shaderkit.programs import load_manifest
from shaderkit.variants import VariantResolver

MANIFEST = """\
[axes.A]
values = [0, 1, 2]
[axes.B]
values = [0, 1, 2]
[axes.C]
values = [0, 1]
[programs.p]
fragment = "p.frag"
axes = ["A", "B", "C"]
"""

CONDITIONS = st.sampled_from(["A == 1", "A > 0", "B", "B == 2 || C", "defined(C) && C", "A == 0 && B == 1",
                              "A + B > 2", "!C"])
BODIES = st.sampled_from(["float f{k};", "int i{k} = B;", "float g{k} = float(A) * 2.0;", "",
                          "#define Q{k} 1", "vec3 v{k};"])


@st.composite
def sources(draw):
    lines = ["#ifdef GL_ES", "precision highp float;", "#endif"]
    for k in range(draw(st.integers(1, 6))):
        cond, body = draw(CONDITIONS), draw(BODIES).format(k=k)
        if draw(st.booleans()):  # a dependent axis: only looked at under another's value
            inner = draw(CONDITIONS)
            lines += [f"#if {cond}", f"#if {inner}", body, "#else", f"float e{k};", "#endif", "#endif"]
        else:
            lines += [f"#if {cond}", body, "#elif C", f"float c{k};", "#endif"]
    return "\n".join(lines + ["out vec4 color;", "void main() { color = vec4(1.0); }"]) + "\n"


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sources())
def test_tree_equals_direct_preprocessing(tmp_path, source):
    (tmp_path / "p.frag").write_text(source)
    (tmp_path / "programs.toml").write_text(MANIFEST)
    manifest = load_manifest(tmp_path / "programs.toml")
    resolver = VariantResolver(manifest)
    program = manifest.programs["p"]
    direct = Preprocessor([str(tmp_path)])
    for target in ("gl330", "es300"):
        for key in resolver.all_keys(program):
            unit = resolver.resolve(key, target).units["fragment"]
            expected = direct.preprocess(str(tmp_path / "p.frag"), target=target,
                                         defines={k: str(v) for k, v in key.values})
            assert unit.canonical_hash == expected.canonical_hash, (key, target, unit.text, expected.text)
            assert not set(unit.decided) & unit.used_identifiers  # decided names never reach the driver


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sources())
def test_residual_equals_direct_preprocessing(tmp_path, source):
    """The matrix's residual walk (one preprocess with the axes unknown, then per key) gives
    every key the canonical text that preprocessing with all its defines gives."""
    from shaderkit.matrix import Matrix, matrix_keys

    (tmp_path / "p.frag").write_text(source)
    (tmp_path / "programs.toml").write_text(MANIFEST)
    manifest = load_manifest(tmp_path / "programs.toml")
    resolver = VariantResolver(manifest)
    matrix = Matrix(resolver)
    program = manifest.programs["p"]
    direct = Preprocessor([str(tmp_path)])
    for target in ("gl330", "es300"):
        part = matrix.stage(program, "fragment", target)
        for values in matrix_keys(resolver, program):
            expected = direct.preprocess(str(tmp_path / "p.frag"), target=target,
                                         defines={k: str(v) for k, v in values.items()})
            tid = part.residual.text_id(values)
            assert part.residual.canonical_text(tid) == expected.canonical_text, (values, target)
    assert matrix.fallbacks == 0
