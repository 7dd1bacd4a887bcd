"""Differential tests against glslangValidator -E, the oracle for macro semantics.

Hypothesis writes conditional-heavy sources; glslang -E of our flattened text must give the
same token stream as glslang -E of the original with the same defines.  Where glslang rejects
the original, we must reject it too (or hand glslang a text it rejects the same way).
Also: the preprocessor never fails with anything but the project's own errors.
"""

from __future__ import annotations

import os
import shutil

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shaderkit import preprocess
from shaderkit.errors import PreprocessError, ShaderkitError
from shaderkit.oracle import glslang_preprocess, glslang_preprocess_text, token_stream

NAMES = ["A", "B", "C", "D"]

if shutil.which("glslangValidator") is None:
    if os.environ.get("CI") == "true":
        raise RuntimeError("glslangValidator is required under CI (apt-get install glslang-tools)")
    pytest.skip("glslangValidator not installed (apt-get install glslang-tools)", allow_module_level=True)


def expressions(depth: int = 2):
    leaf = st.one_of(st.integers(0, 9).map(str), st.sampled_from(NAMES + ["U"]),
                     st.sampled_from(NAMES).map(lambda n: f"defined({n})"),
                     st.sampled_from(NAMES).map(lambda n: f"defined {n}"))
    if depth == 0:
        return leaf
    sub = expressions(depth - 1)
    binary = st.tuples(sub, st.sampled_from(["+", "-", "*", "==", "!=", "<", ">=", "&&", "||",
                                             "&", "|", "^", "<<"]), sub).map(
        lambda t: f"({t[0]} {t[1]} {t[2]})" if t[1] != "<<" else f"({t[0]} << 2)")
    div = st.tuples(sub, st.sampled_from(["/", "%"]), st.integers(1, 5)).map(lambda t: f"({t[0]} {t[1]} {t[2]})")
    unary = st.tuples(st.sampled_from(["!", "-", "~"]), sub).map(lambda t: f"{t[0]}({t[1]})")
    return st.one_of(leaf, binary, div, unary)


@st.composite
def programs(draw):
    lines = ["#version 330"]
    depth = 0
    for k in range(draw(st.integers(1, 16))):
        kind = draw(st.sampled_from(["code", "define", "undef", "if", "ifdef", "elif", "else", "endif"]))
        if kind == "code":
            lines.append(f"int v{k} = {draw(st.sampled_from(NAMES))} + {k};")
        elif kind == "define":
            name = draw(st.sampled_from(NAMES))
            lines += [f"#ifndef {name}", f"#define {name} {draw(expressions(1))}", "#endif"]
        elif kind == "undef":
            lines.append(f"#undef {draw(st.sampled_from(NAMES))}")
        elif kind in ("if", "ifdef"):
            lines.append(f"#if {draw(expressions())}" if kind == "if"
                         else f"#ifdef {draw(st.sampled_from(NAMES + ['U']))}")
            depth += 1
        elif depth and kind == "elif":
            lines.append(f"#elif {draw(expressions())}")
        elif depth and kind == "else":
            lines += ["#else", f"int e{k};"]
            lines.append("#endif")
            depth -= 1
        elif depth and kind == "endif":
            lines.append("#endif")
            depth -= 1
    lines += ["#endif"] * depth
    defines = draw(st.dictionaries(st.sampled_from(NAMES), st.integers(0, 3).map(str), max_size=3))
    return "\n".join(lines) + "\nvoid main() {}\n", defines


@pytest.mark.slow
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(programs())
def test_flattened_text_has_the_oracles_token_stream(tmp_path, case):
    source, defines = case
    path = tmp_path / "gen.frag"
    path.write_text(source)
    rc, expected = glslang_preprocess(str(path), defines=defines)
    try:
        unit = preprocess(path, defines=defines, unknown=["U"])  # U: a macro we may not decide
    except PreprocessError:
        assert rc != 0, f"we rejected what glslang accepts:\n{source}"
        return
    rc2, ours = glslang_preprocess_text(unit.text)
    if rc != 0:
        assert rc2 != 0, f"glslang rejects the original but not our output:\n{source}"
        return
    assert rc2 == 0, ours
    assert token_stream(ours) == token_stream(expected), source


FUZZ_PIECES = st.sampled_from([
    "#include \"a.glsl\"", "#include <b.glsl>", "#include \"", "#include", "#if", "#if A", "#if (",
    "#elif 1", "#else", "#endif", "#define A", "#define A(x) x", "#define A 1", "#undef A",
    "#ifdef A", "#ifndef B", "#pragma once", "#version 330", "#version 300 es", "#line 5",
    "#extension GL_GOOGLE_include_directive : enable", "/*", "*/", "// \\", "\\", "float x;",
    "#if defined(A) && A(1) > 0", "#if 1 / 0", "#error x", "\ufeff", "\r", "\t#  if 1", "#if A(",
])


@pytest.mark.slow
@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(FUZZ_PIECES, max_size=12), st.lists(FUZZ_PIECES, max_size=6),
       st.sampled_from([None, "gl330", "es300"]), st.binary(max_size=4))
def test_fuzz_only_units_or_own_errors(tmp_path, top, inc, target, junk):
    (tmp_path / "a.glsl").write_text("\n".join(inc) + "\n")
    (tmp_path / "b.glsl").write_bytes(junk)
    (tmp_path / "main.frag").write_text("\n".join(top) + "\n")
    try:
        unit = preprocess(tmp_path / "main.frag", target=target, defines={"A": "1"})
    except ShaderkitError:
        return
    assert unit.text.endswith("\n")
    for line in range(1, len(unit.lines) + 1):
        unit.locate(line)
