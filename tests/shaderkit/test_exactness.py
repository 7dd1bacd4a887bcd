"""Exactness on sources nobody here wrote (issue 13): their own #line, comments inside directives,
__LINE__, macro expansion in #if, deep inputs, garbage after #else, integer edges, backslashes.

Where a real compiler can say what a source means, it does: Mesa and glslangValidator compile our
output (``check_files``) and glslangValidator -E evaluates the original (the oracle).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit import preprocess
from shaderkit.check import check_files
from shaderkit.errors import LimitExceededError, PreprocessError
from shaderkit.oracle import glslang_preprocess, glslang_preprocess_text, token_stream

ROOT = Path(__file__).resolve().parents[2]


def write(tmp: Path, files: dict) -> None:
    for name, text in files.items():
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_text(text)


# -- 1, 3: a source's own #line -------------------------------------------------------------------
ALPINE_LIKE = {
    # as in Alpine's shaders: #line after includes, so their own compiles count from the file
    "shared_config.glsl": "".join(f"// shared config line {k}\n" for k in range(1, 15))
                          + "uniform float shared_value;\n" + "".join(f"// more {k}\n" for k in range(20)),
    "tile.glsl": '#include "shared_config.glsl"\n#line 22\n'
                 + "".join(f"// tile helper {k}\n" for k in range(1, 12))
                 + "float tile_height() { return shared_value + planted_in_tile; }\n",
    "tile.frag": '#version 300 es\nprecision highp float;\n#include "tile.glsl"\n#line 32\n'
                 + "".join(f"// body {k}\n" for k in range(1, 14))
                 + "out vec4 colour;\nvoid main() {\n    colour = vec4(tile_height() + planted_in_frag);\n}\n",
}


def _line_of(path: Path, needle: str) -> int:
    return next(k for k, text in enumerate(path.read_text().split("\n"), 1) if needle in text)


@pytest.mark.gl
@pytest.mark.parametrize("plant", ["planted_in_tile", "planted_in_frag"])
@pytest.mark.parametrize("target", ["gl330", "es300"])
def test_errors_after_a_sources_own_line_directive_map_to_their_file_and_line(tmp_path, target, plant,
                                                                             gl_context, glslang_validator):
    files = dict(ALPINE_LIKE)
    other = {"planted_in_tile": "planted_in_frag", "planted_in_frag": "planted_in_tile"}[plant]
    files = {name: text.replace(f" + {other}", "") for name, text in files.items()}
    if target == "gl330":
        files["tile.frag"] = files["tile.frag"].replace("#version 300 es\n", "#version 330\n")
    write(tmp_path, files)
    report = check_files([str(tmp_path / "tile.frag")], target=target)
    found = {(Path(d.path).name, d.line) for d in report.errors if d.path}
    home = "tile.glsl" if plant == "planted_in_tile" else "tile.frag"
    assert found == {(home, _line_of(tmp_path / home, plant))}, [str(d) for d in report.errors]


def test_string_line_directives_survive_without_their_extension(tmp_path, glslang_validator):
    """GL_GOOGLE_cpp_style_line_directive is removed; its #line N "file" must not stay behind."""
    write(tmp_path, {"a.frag": '#version 330\n#extension GL_GOOGLE_cpp_style_line_directive : require\n'
                               '#line 10 "other.glsl"\nout vec4 c;\nvoid main() { c = vec4(1.0); }\n'})
    unit = preprocess(tmp_path / "a.frag")
    assert "GL_GOOGLE_cpp_style_line_directive" not in unit.text and '// #line 10 "other.glsl"' in unit.text
    out = tmp_path / "flat.frag"
    out.write_text(unit.text)
    done = subprocess.run([glslang_validator, str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout


# -- 4: a comment from a directive line into the next --------------------------------------------
def test_comment_inside_a_directive_joins_as_the_oracle_does(tmp_path, glslang_validator):
    src = "#version 330\n#define Q 2\n#if Q /* a comment that\nspans lines */ == 2\nint two;\n#else\nint other;\n#endif\n"
    write(tmp_path, {"a.frag": src})
    ours = token_stream(glslang_preprocess_text(preprocess(tmp_path / "a.frag").text)[1])
    assert ours == token_stream(glslang_preprocess_text(src)[1])
    assert "two" in ours and "==" not in ours


# -- 6: macro expansion in #if --------------------------------------------------------------------
@pytest.mark.gl
def test_macro_arguments_and_rescans_in_if_follow_c(tmp_path, gl_context):
    write(tmp_path, {
        "a.frag": "#version 330\n"
                  "#define is_defined(arg) defined arg\n#define foo bar\n#undef bar\n"
                  "#if is_defined(foo)\nint glcpp_142_true;\n#endif\n"
                  "#define CAT(a, b) a##b\n#define XCAT(a, b) CAT(a, b)\n#define V W\n#define W0 10\n#define V0 20\n"
                  "#if XCAT(V, 0) == 10\nint two_level_paste;\n#endif\n"
                  "#define AT_LEAST(v) (__VERSION__ >= v)\n#define CHECK AT_LEAST\n"
                  "#if CHECK(330)\nint rescanned_with_what_follows;\n#endif\n"
                  "out vec4 c;\nvoid main() { c = vec4(1.0); }\n"})
    text = preprocess(tmp_path / "a.frag").text
    for name in ("glcpp_142_true", "two_level_paste", "rescanned_with_what_follows"):
        assert f"int {name};" in text
    # Mesa agrees (the conditions as written; our output no longer has them)
    probe = text.replace("int two_level_paste;", "").replace("out vec4 c;", "#if XCAT(V, 0) != 10\n#error\n#endif\nout vec4 c;")
    (tmp_path / "probe.frag").write_text(probe)
    assert not check_files([str(tmp_path / "probe.frag")], target="gl330").errors


# -- 7: deep inputs -------------------------------------------------------------------------------
DEEP = {
    "parens": ("#if " + "(" * 500 + "1" + ")" * 500 + "\nint a;\n#endif\n", LimitExceededError),
    "chain": ("#define M0 1\n" + "".join(f"#define M{k} M{k - 1}\n" for k in range(1, 501)) + "#if M500\nint a;\n#endif\n",
              None),
    "minus": ("#if " + "-" * 5000 + "1\nint a;\n#endif\n", None),
    "doubling": ("#define X0 1\n" + "".join(f"#define X{k} (X{k - 1}+X{k - 1})\n" for k in range(1, 41))
                 + "#if X39\nint a;\n#endif\n", LimitExceededError),
    "nested": ("#if 1\n" * 3000 + "int a;\n" + "#endif\n" * 3000, None),
}


@pytest.mark.parametrize("case", sorted(DEEP))
def test_deep_inputs_give_a_result_or_a_clean_error_within_a_second(tmp_path, case):
    src, error = DEEP[case]
    write(tmp_path, {"a.frag": "#version 330\n" + src})
    start = time.perf_counter()
    if error is None:
        assert "int a;" in preprocess(tmp_path / "a.frag").text
    else:
        with pytest.raises(error):
            preprocess(tmp_path / "a.frag")
    assert time.perf_counter() - start < 1.0
    done = subprocess.run([sys.executable, str(ROOT / "cli.py"), "preprocess", str(tmp_path / "a.frag")],
                          capture_output=True, text=True, timeout=30)
    assert "Traceback" not in done.stderr and done.returncode == (0 if error is None else 2), done.stderr


# -- 8: garbage after #else / #endif --------------------------------------------------------------
@pytest.mark.parametrize("src, name", [
    ("#if 0\nint a;\n#else junk\nint b;\n#endif\n", "else"),
    ("#if 1\nint a;\n#endif junk\n", "endif"),
    ("#if 0\n#if 1\n#else junk\n#endif\n#endif\n", "else"),   # in a dead group too, as the drivers
])
def test_tokens_after_else_or_endif_are_an_error(tmp_path, src, name, glslang_validator):
    write(tmp_path, {"a.frag": "#version 330\n" + src})
    with pytest.raises(PreprocessError, match=rf"unexpected tokens after #{name}: 'junk'") as err:
        preprocess(tmp_path / "a.frag")
    assert err.value.site.line == 1 + src.split("\n").index(next(l for l in src.split("\n") if "junk" in l)) + 1
    oracle = subprocess.run([glslang_validator, "-E", str(tmp_path / "a.frag")], capture_output=True, text=True)
    assert "unexpected tokens following directive" in oracle.stdout + oracle.stderr
    assert preprocess_ok(tmp_path, "#if 1\nint a;\n#endif // a comment is no token\n")


def preprocess_ok(tmp: Path, src: str) -> bool:
    write(tmp, {"ok.frag": "#version 330\n" + src})
    return "int a;" in preprocess(tmp / "ok.frag").text


# -- 9: integer edges, as glslang ----------------------------------------------------------------
@pytest.mark.parametrize("expr", [
    "(-2147483647 - 1) / -1 == 0", "(-2147483647 - 1) % -1 == 0", "-1 >> 100 == -1", "1 << 100 == 16",
    "1 << 32 == 1", "-16 >> 2 == -4", "(1 << 31) < 0", "2147483647 + 1 < 0",
])
def test_integer_edge_cases_match_glslang(tmp_path, expr, glslang_validator):
    src = f"#version 330\n#if {expr}\nint yes;\n#else\nint no;\n#endif\n"
    write(tmp_path, {"a.frag": src})
    oracle = token_stream(glslang_preprocess_text(src)[1])
    ours = token_stream(glslang_preprocess_text(preprocess(tmp_path / "a.frag").text)[1])
    assert ours == oracle and "yes" in oracle


# -- 10: a backslash in an include name ------------------------------------------------------------
def test_an_include_with_a_backslash_resolves_as_in_glslang(tmp_path):
    write(tmp_path, {"a.frag": '#version 330\n#include "inc2\\\\bar.h"\n', "inc2/bar.h": "float bar;\n"})
    unit = preprocess(tmp_path / "a.frag")
    assert unit.lines == ["#version 330", "float bar;"]
    assert unit.locate(2) == (str(tmp_path / "inc2" / "bar.h"), 1)


# -- 2: program identity through token pasting and macro bodies -------------------------------------
MACRO_LINES = [
    "#define PASTE(a, b) a##b", "#define PICK(n) PASTE(OPT_, n)", "#define USE OPT_B",
    "int x = PICK(A);", "int y = USE;", "int z = OPT_C;", "int w = USE2;", "int v = 1;",
]


@st.composite
def _macro_programs(draw):
    body = draw(st.lists(st.sampled_from(MACRO_LINES), min_size=1, max_size=6))
    values = draw(st.lists(st.sampled_from(["1", "2"]), min_size=3, max_size=3))
    other = draw(st.lists(st.sampled_from(["1", "2"]), min_size=3, max_size=3))
    return "#version 330\n" + "\n".join(body) + "\n", values, other


@settings(max_examples=40, deadline=None)
@given(case=_macro_programs())
def test_equal_canonical_hashes_mean_identical_token_streams(tmp_path_factory, case, glslang_validator):
    """The use analysis is conservative: a name formed by ## or reached through a define counts."""
    text, first, second = case
    tmp = tmp_path_factory.mktemp("m")
    (tmp / "a.frag").write_text(text)
    units, streams = [], []
    for values in (first, second):
        defines = {"OPT_A": values[0], "OPT_B": values[1], "OPT_C": values[2], "USE2": "OPT_A"}
        units.append(preprocess(tmp / "a.frag", defines=defines))
        rc, out = glslang_preprocess(str(tmp / "a.frag"), defines=defines)
        streams.append(token_stream(out))
    if units[0].canonical_hash == units[1].canonical_hash:
        assert streams[0] == streams[1], (text, first, second)


def test_pasted_and_indirect_names_are_used(tmp_path):
    write(tmp_path, {"a.frag": "#version 330\n#define PASTE(a, b) a##b\n#define PICK(n) PASTE(OPT_, n)\n"
                               "int x = PICK(A);\n",
                     "b.frag": "#version 330\nint y = USE;\n"})
    one, two = (preprocess(tmp_path / "a.frag", defines={"OPT_A": v}) for v in ("1", "2"))
    assert one.canonical_hash != two.canonical_hash and one.effective_defines == {"OPT_A": "1"}
    chained = preprocess(tmp_path / "b.frag", defines={"USE": "OPT_B", "OPT_B": "1", "UNUSED": "3"})
    assert chained.effective_defines == {"USE": "OPT_B", "OPT_B": "1"}
