"""``__LINE__`` reached through macros (issue 13, item 5): written as the number the source means
there, whatever the flattening removed, injected or included before it.

The oracle is glslangValidator -E: it preprocesses the original file (with the same -D values),
and then our flattened text, which is itself valid GLSL; the integer token streams must agree.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit import Preprocessor, preprocess
from shaderkit.oracle import glslang_preprocess, glslang_preprocess_text, token_stream
from shaderkit.residual import Residual, Undecidable
from shaderkit.source import SourceCache
from shaderkit.splice import same_structure, splice_unit
from shaderkit.unit import Unit

INCLUDE = "#extension GL_GOOGLE_include_directive : require\n"
SHIFT = "#if 0\nint removed;\nint removed_too;\n#endif\n"   # lines the flattening drops

CASES = {
    # the issue's example, lines removed before it and a define injected
    "object and function-like": {"main.frag": "#version 330\n" + SHIFT +
                                 "#define HERE __LINE__\n#define AT(x) (x + __LINE__)\n"
                                 "const int L = HERE;\nconst int M = AT(1);\n"},
    "chains, late bound": {"main.frag": "#version 330\n" + SHIFT +
                           "#define A B\n#define F(x) G(x, A)\n#define G(x, y) (x * y + __LINE__)\n"
                           "const int a = A;\n#define B __LINE__\nconst int b = A;\n"
                           "const int c = F(2);\nconst int d = F(A);\n"},
    "in included files": {"main.frag": "#version 330\n" + INCLUDE + SHIFT +
                          '#define MAIN_LINE (__LINE__ * 10)\n#include "lib.glsl"\n'
                          "const int after_include = LIB_LINE + MAIN_LINE;\n",
                          "lib.glsl": SHIFT + "#define LIB_LINE __LINE__\nconst int lib = LIB_LINE;\n"
                                      "const int lib_main = MAIN_LINE;\n"},
    "#line in 330": {"main.frag": "#version 330\n" + SHIFT + "#define HERE __LINE__\n#line 100\n"
                                  "const int a = HERE;\nconst int b = __LINE__;\n"},
    "#line below 330": {"main.frag": "#version 150\n" + SHIFT + "#define HERE __LINE__\n#line 100\n"
                                     "const int a = HERE;\nconst int b = __LINE__;\n"},
    "#line in ES": {"main.frag": "#version 300 es\n" + SHIFT + "#define HERE __LINE__\n#line 100\n"
                                 "const int a = HERE;\n"},
    "#line in an include": {"main.frag": "#version 330\n" + INCLUDE + '#include "lib.glsl"\n'
                                         "const int main_line = HERE;\n",
                            "lib.glsl": "#define HERE __LINE__\n#line 500\nconst int lib = HERE;\n"},
    "calls over lines": {"main.frag": "#version 330\n" + SHIFT +
                         "#define HERE __LINE__\n#define AT(x) (x + __LINE__)\n#define G(x) x\n"
                         "#define Q(x) x\n#define CALLAT AT\n#define G2(y) (y + __LINE__)\n"
                         "#define K(x) x + __LINE__ + G2\n#define E(x) x HERE\n"
                         "const int a = AT(\n1\n);\nconst int b = G(\nHERE\n);\n"
                         "const int c = AT(AT(\n1)\n);\nconst int d = G(\n__LINE__\n);\n"
                         "const int e = AT\n(\n1\n)\n;\nconst int f = Q(\n Q(__LINE__\n )\n );\n"
                         "const int g = CALLAT\n(\nHERE\n);\nconst int h = K(1)\n\n(5);\n"
                         "const int i = E(1\n), j = HERE;\n"},
    "redefined and undefined": {"main.frag": "#version 330\n" + SHIFT +
                                "#define H __LINE__\nconst int a = H;\n#undef H\n#define H (__LINE__ * 2)\n"
                                "const int b = H;\n#undef H\n#if 0\n#define H 0\n#else\n#define H (1 + __LINE__)\n"
                                "#endif\nconst int c = H;\n"},
    "pasting": {"main.frag": "#version 330\n" + SHIFT +
                "#define CAT(a, b) a ## b\n#define LN CAT(__LI, NE__)\n#define LN2 __LI ## NE__\n"
                "#define P(x) x ## 0\nconst int a = LN;\nconst int b = LN2;\nint c = P(\n__LINE__);\n"},
}


def write(root: Path, files: dict) -> None:
    for name, text in files.items():
        (root / name).write_text(text)


def against_glslang(root: Path, defines: dict | None = None) -> Unit:
    """Our flattened text through glslang -E gives the tokens glslang -E gives the original."""
    main = str(root / "main.frag")
    unit = preprocess(main, include_dirs=[str(root)], defines=defines)
    rc, oracle = glslang_preprocess(main, defines=defines, include_dirs=[str(root)])
    assert rc == 0, oracle
    rc, ours = glslang_preprocess_text(unit.text)
    assert rc == 0, ours
    assert token_stream(ours) == token_stream(oracle), unit.text
    return unit


@pytest.mark.parametrize("case", sorted(CASES))
def test_line_through_macros_is_the_source_line_for_glslang(tmp_path, case, glslang_validator):
    write(tmp_path, CASES[case])
    unit = against_glslang(tmp_path, {"INJECTED": "1", "OTHER": "2"})
    assert not unit.line_positions and not unit.line_unknown
    # what a driver compiles does not depend on where the lines landed: no call left that reaches
    # __LINE__ (pasting raw arguments forms a name, no number: left as written)
    code = [line for line in unit.lines if not line.lstrip().startswith("#")]
    assert not any(name in line for line in code for name in ("HERE", "AT(", "LIB_LINE", "MAIN_LINE",
                                                               "CALLAT", "= H;", "LN"))
    assert len(unit.lines) == unit.origin_map.line_count


FUZZ_DEFINES = ["#define HERE __LINE__", "#define AT(x) (x + __LINE__)", "#define G(x) x",
                "#define Q(x, y) (x * y)", "#define A B", "#define B __LINE__", "#define CALLAT AT",
                "#define E(x) x HERE", "#define PI 3", "#define CAT(a, b) a ## b", "#define EMPTY",
                "#define K(x) x + __LINE__ + G", "#define TWICE(x) x + x", "#define NEST(x) AT(G(x))",
                "#define TAIL 1 + AT", "#define SELF SELF + __LINE__"]
_GAP = st.sampled_from(["", " ", "\n", " /* a\n comment */ ", " // to the end\n"])
_EXPR = st.recursive(
    st.sampled_from(["HERE", "A", "B", "PI", "1", "__LINE__", "EMPTY", "G", "SELF"]),
    lambda inner: st.one_of(
        st.tuples(st.sampled_from(["AT", "G", "E", "TWICE", "NEST", "K", "CALLAT", "TAIL"]), _GAP, _GAP,
                  inner, _GAP).map(lambda t: f"{t[0]}{t[1]}({t[2]}{t[3]}{t[4]})"),
        st.tuples(st.sampled_from(["Q", "CAT"]), inner, _GAP, inner).map(lambda t: f"{t[0]}({t[1]},{t[2]}{t[3]})"),
        st.tuples(inner, _GAP, inner).map(lambda t: f"{t[0]}{t[1]}+ {t[2]}")),
    max_leaves=6)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(version=st.sampled_from(["330", "150", "300 es"]), line=st.booleans(),
       order=st.permutations(FUZZ_DEFINES), exprs=st.lists(_EXPR, min_size=1, max_size=3))
def test_random_calls_give_glslangs_numbers(tmp_path_factory, version, line, order, exprs, glslang_validator):
    root = tmp_path_factory.mktemp("f")
    body = [f"int v{k} = {e};" for k, e in enumerate(exprs)]
    src = "\n".join([f"#version {version}", SHIFT.rstrip("\n"), *order] + ["#line 200"] * line + body) + "\n"
    write(root, {"main.frag": src})
    main = str(root / "main.frag")
    rc, oracle = glslang_preprocess(main, defines={"D": "1"})
    unit = preprocess(main, defines={"D": "1"})
    if rc == 0 and not unit.line_positions:   # SELF, for one, is left to the driver
        assert token_stream(glslang_preprocess_text(unit.text)[1]) == token_stream(oracle), src
    assert len(unit.lines) == len(preprocess(main).lines) + 1   # one line per line, one injected


def test_the_issues_example_gives_the_source_lines(tmp_path):
    write(tmp_path, CASES["object and function-like"])
    unit = preprocess(tmp_path / "main.frag", defines={"X": "1"})
    assert unit.lines[-2:] == ["const int L = 8;", "const int M = (1 + 9);"]


def test_a_call_over_lines_keeps_every_line(tmp_path):
    write(tmp_path, {"main.frag": "#version 330\n#define AT(x) (x + __LINE__)\nconst int a = AT( // one\n"
                                  "  1 /* two\n  */\n);  int b;\n"})
    unit = preprocess(tmp_path / "main.frag")
    assert unit.lines[2:] == ["const int a = (1 + 6)", "", "", ";  int b;"]
    assert unit.locate(6) == (str(tmp_path / "main.frag"), 6)


def test_comments_strings_and_unrelated_macros_stay_as_written(tmp_path, glslang_validator):
    write(tmp_path, {"main.frag": "#version 330\n" + SHIFT +
                     "#define HERE __LINE__\n#define PI 3.14159\n#define SQ(x) ((x) * (x))\n"
                     "// HERE, AT(1) and __LINE__ in a comment\n"
                     "/* __LINE__\n   HERE */ float p = PI + float(HERE) + SQ(PI); // __LINE__ HERE\n"
                     "float q = SQ(2.0);\n"})
    unit = against_glslang(tmp_path, {"D": "1"})
    assert unit.lines[-4:] == ["// HERE, AT(1) and __LINE__ in a comment",
                               "/* __LINE__",
                               "   HERE */ float p = PI + float(11) + SQ(PI); // __LINE__ HERE",
                               "float q = SQ(2.0);"]
    write(tmp_path, {"s.frag": '#version 460\n#extension GL_EXT_debug_printf : enable\n#define HERE __LINE__\n'
                               'void main() { debugPrintfEXT("HERE __LINE__ %d", HERE); }\n'})
    assert preprocess(tmp_path / "s.frag", defines={"D": "1"}).lines[-1] == \
        'void main() { debugPrintfEXT("HERE __LINE__ %d", 4); }'


def test_a_text_without_such_macros_is_untouched(tmp_path):
    src = "#version 330\n#define PI 3.14159\n#define SQ(x) ((x) * (x))\nfloat p = SQ(PI);\n"
    write(tmp_path, {"main.frag": src})
    unit = preprocess(tmp_path / "main.frag")
    assert unit.text == src and unit.line_macros is None


def test_what_cannot_be_written_exactly_is_left_to_the_driver_and_keeps_positions(tmp_path):
    # a self-referencing macro: its painted name would expand again in the driver
    write(tmp_path, {"main.frag": "#version 330\n#define foo foo + __LINE__\nint a = foo;\n",
                     "cond.frag": "#version 330\n#if __LINE__ > MODE\nint x;\n#endif\n"})
    unit = preprocess(tmp_path / "main.frag", defines={"X": "1"})
    assert unit.lines[-1] == "int a = foo;" and unit.line_positions
    assert unit.canonical_text == unit.text           # positions are part of the program
    again = Unit.from_origin_json(unit.text, unit.to_origin_json())
    assert again.line_positions and again.canonical_hash == unit.canonical_hash
    kept = preprocess(tmp_path / "cond.frag", unknown=["MODE"])
    assert kept.line_positions


def test_a_function_like_name_before_a_parenthesis_it_did_not_meet_is_left(tmp_path):
    write(tmp_path, {"main.frag": "#version 330\n#define FN(x) x\n#define PAREN (__LINE__)\n"
                                  "int a = FN PAREN;\n"})
    unit = preprocess(tmp_path / "main.frag")
    assert unit.lines[-1] == "int a = FN PAREN;" and unit.line_positions


@pytest.mark.parametrize("code", [
    "int a = " + "G(" * 2000 + "HERE" + ")" * 2000 + ";",                  # arguments nested deeply
    "int a = X39;",                                                       # a macro that doubles
])
def test_deep_calls_are_left_to_the_driver_within_a_second(tmp_path, code):
    import time

    write(tmp_path, {"main.frag": "#version 330\n#define G(x) x\n#define HERE __LINE__\n#define X0 HERE\n"
                     + "".join(f"#define X{k} (X{k - 1}+X{k - 1})\n" for k in range(1, 41)) + code + "\n"})
    start = time.perf_counter()
    unit = preprocess(tmp_path / "main.frag")
    assert time.perf_counter() - start < 1.0
    assert unit.lines[-1] == code and unit.line_positions


def test_the_expansion_memo_sees_a_macro_defined_before_the_include(tmp_path):
    write(tmp_path, {"lib.glsl": "int lib = HERE;\n",
                     "plain.frag": '#version 330\n#include "lib.glsl"\n',
                     "lined.frag": '#version 330\n#define HERE __LINE__\n#include "lib.glsl"\n'})
    pp = Preprocessor([str(tmp_path)])
    for _ in range(3):   # the memo records from the second walk of the file on
        assert pp.preprocess(str(tmp_path / "plain.frag"), defines={"N": str(_)}).lines[-1] == "int lib = HERE;"
    assert pp.expansions
    assert pp.preprocess(str(tmp_path / "lined.frag")).lines[-1] == "int lib = 1;"
    for _ in range(2):
        assert pp.preprocess(str(tmp_path / "lined.frag"), defines={"N": str(_)}).lines[-1] == "int lib = 1;"
    assert pp.preprocess(str(tmp_path / "plain.frag"), defines={"N": "9"}).lines[-1] == "int lib = HERE;"


def test_the_expansion_memo_sees_a_name_defined_later(tmp_path):
    """A replay is used only when every name the include's walk looked up means the same: names
    that were no macro when it was recorded are among them."""
    write(tmp_path, {"lib.glsl": "int lib = X;\n",
                     "one.frag": '#version 330\n#define HERE __LINE__\n#include "lib.glsl"\n',
                     "two.frag": '#version 330\n#define HERE __LINE__\n#define X __LINE__\n#include "lib.glsl"\n'})
    pp = Preprocessor([str(tmp_path)])
    for n in range(3):
        assert pp.preprocess(str(tmp_path / "one.frag"), defines={"N": str(n)}).lines[-1] == "int lib = X;"
    assert pp.preprocess(str(tmp_path / "two.frag")).lines[-1] == "int lib = 1;"


def test_the_expansion_memo_tells_requested_unknowns_from_undecided_ones(tmp_path):
    write(tmp_path, {"lib.glsl": "int lib = AT(K);\n",
                     "one.frag": '#version 330\n#define AT(x) (x + __LINE__)\n#include "lib.glsl"\n',
                     "two.frag": '#version 330\n#define AT(x) (x + __LINE__)\n#if M\n#define K 1\n#endif\n'
                                 '#include "lib.glsl"\n'})
    pp = Preprocessor([str(tmp_path)])
    for n in range(3):
        unit = pp.preprocess(str(tmp_path / "one.frag"), defines={"K": "0", "N": str(n)}, unknown=["K"])
        assert unit.lines[-1] == "int lib = (K + 1);" and not unit.line_unknown
    unit = pp.preprocess(str(tmp_path / "two.frag"), unknown=["M"])
    assert unit.lines[-1] == "int lib = (K + 1);" and unit.line_unknown   # K: 1 or undefined


# -- the edit path -----------------------------------------------------------------------------
EDIT_TOP = '#version 330\n#define HERE __LINE__\n#include "leaf.glsl"\n#include "other.glsl"\n'


@pytest.mark.parametrize("before, after, splices", [
    ("float a;\n", "float a;\nfloat b;\n", True),               # uses nothing that reaches __LINE__
    ("float a;\n", "float a;\nint b = HERE;\n", False),         # now does: written per table
    ("int b = HERE;\n", "\nint b = HERE;\n", False),
])
def test_the_edit_path_declines_uses_of_line_macros(tmp_path, before, after, splices):
    write(tmp_path, {"main.frag": EDIT_TOP, "leaf.glsl": before, "other.glsl": "int o = HERE;\n"})
    pp = Preprocessor([str(tmp_path)])
    unit = pp.preprocess(str(tmp_path / "main.frag"))
    path = os.path.realpath(tmp_path / "leaf.glsl")
    old = pp.cache.get(path)
    (tmp_path / "leaf.glsl").write_text(after)
    os.utime(tmp_path / "leaf.glsl", ns=(10**18, 10**18))
    new = pp.cache.get(path)
    assert same_structure(old, new)
    assert (splice_unit(unit, path, old, new) is not None) == splices
    got = pp.preprocess(str(tmp_path / "main.frag"))
    fresh = Preprocessor([str(tmp_path)], cache=SourceCache()).preprocess(str(tmp_path / "main.frag"))
    assert got.text == fresh.text and got.canonical_hash == fresh.canonical_hash
    assert got.lines[-1] == "int o = 1;"


# -- residual texts and program identity: random sources against key-by-key walks -------------
POOL = [
    "int v{k} = 1;", "#undef HERE\n#define HERE __LINE__", "#undef HERE\n#define HERE (A + __LINE__)",
    "#undef AT\n#define AT(x) (x + __LINE__ + B)", "int h{k} = HERE;", "int a{k} = AT(\nA);",
    "int l{k} = __LINE__;", "#if A == 1\nint r{k};\nint rr{k};\n#endif", "#if B\n#undef HERE\n#define HERE 5\n#endif",
    "#if A > 1\n#line 40\n#endif", "#line 70", "// HERE __LINE__", "float p{k} = PI + float(AT(B));",
    '#include "lib.glsl"',
]
LIB = "#pragma once\n#if B == 0\nint lib_removed;\n#endif\nint lib_h = HERE;\nint lib_l = __LINE__;\n"
MANIFEST = """targets = ["gl330"]
[axes.A]
values = [0, 1, 2]
[axes.B]
values = [0, 1]
[programs.p]
fragment = "p.frag"
axes = ["A", "B"]
"""


@st.composite
def line_sources(draw):
    lines = ["#version 330", "#define PI 3.0", "#define HERE 0", "#define AT(x) x"]
    for k, line in enumerate(draw(st.lists(st.sampled_from(POOL), min_size=1, max_size=8))):
        lines.append(line.format(k=k))
    return "\n".join(lines + ["void main() {}"]) + "\n"


@settings(max_examples=12, deadline=None, derandomize=True)
@given(src=line_sources(), oracle_key=st.sampled_from([(0, 0), (1, 1), (2, 0)]))
def test_residual_texts_and_key_walks_agree_and_match_glslang(src, oracle_key, glslang_validator):
    from shaderkit.matrix import Matrix, matrix_keys
    from shaderkit.programs import load_manifest
    from shaderkit.variants import VariantResolver

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        write(root, {"p.frag": src, "lib.glsl": LIB, "programs.toml": MANIFEST})
        main = str(root / "p.frag")
        keys = [{"A": a, "B": b} for a in (0, 1, 2) for b in (0, 1)]
        fresh = {tuple(k.values()): preprocess(main, defines={n: str(v) for n, v in k.items()}) for k in keys}
        # one text per key, as the matrix builds it from the residual, equals the key's own walk
        residual_unit = preprocess(main, defines={"A": "0", "B": "0"}, unknown=("A", "B"))
        try:
            residual = Residual(residual_unit, ("A", "B"), {"A": 3, "B": 2})
        except Undecidable:
            residual = None
        for k in keys:
            if residual is None:
                break
            try:
                tid = residual.text_id(k)
            except Undecidable:
                break
            assert residual.canonical_hash(tid) == fresh[tuple(k.values())].canonical_hash, (src, k)
        manifest = load_manifest(root / "programs.toml")
        resolver = VariantResolver(manifest)
        program = manifest.programs["p"]
        values = matrix_keys(resolver, program)
        assert Matrix(resolver).program_hashes(program, "gl330", values) == [
            resolver.resolve(resolver.key(program, v), "gl330").program_hash for v in values]
        # the numbers are glslang's for the original source
        unit = fresh[oracle_key]
        defines = {"A": str(oracle_key[0]), "B": str(oracle_key[1])}
        rc, oracle = glslang_preprocess(main, defines=defines, include_dirs=[tmp])
        if rc == 0:
            rc, ours = glslang_preprocess_text(unit.text)
            assert rc == 0 and token_stream(ours) == token_stream(oracle), (src, unit.text)
        # program identity: equal canonical hashes mean the same tokens for glslang
        by_hash: dict = {}
        for k, u in fresh.items():
            by_hash.setdefault(u.canonical_hash, []).append(u)
        for same in by_hash.values():
            if len(same) > 1:
                streams = {tuple(token_stream(glslang_preprocess_text(u.text)[1])) for u in same[:2]}
                assert len(streams) == 1, src


def test_a_macro_an_undecided_group_redefines_makes_the_residual_undecidable(tmp_path):
    write(tmp_path, {"p.frag": "#version 330\n#define HERE __LINE__\n#if B\n#undef HERE\n#define HERE 5\n"
                               "#endif\nint h = HERE;\n"})
    unit = preprocess(tmp_path / "p.frag", defines={"B": "0"}, unknown=["B"])
    assert unit.line_unknown
    with pytest.raises(Undecidable, match="__LINE__"):
        Residual(unit, ("B",), {"B": 2})
    assert preprocess(tmp_path / "p.frag", defines={"B": "0"}).lines[-1] == "int h = 7;"
    assert preprocess(tmp_path / "p.frag", defines={"B": "1"}).lines[-1] == "int h = HERE;"   # 5


def test_injected_values_stay_names_in_a_rewritten_call(tmp_path):
    write(tmp_path, {"p.frag": "#version 330\n#define AT(x) (x + __LINE__ + MODE)\nint a = AT(MODE);\n"})
    key = preprocess(tmp_path / "p.frag", defines={"MODE": "2"})
    residual = preprocess(tmp_path / "p.frag", defines={"MODE": "0"}, unknown=["MODE"])
    assert key.lines[-1] == residual.lines[-1] == "int a = (MODE + 3 + MODE);"
    assert key.effective_defines == {"MODE": "2"}

