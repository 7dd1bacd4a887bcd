"""Preprocessor behaviour on real files: includes, once, conditionals, injection, mapping."""

from __future__ import annotations

import os
import time

import pytest

from shaderkit import Preprocessor, preprocess
from shaderkit.errors import (
    IncludeCycleError,
    IncludeEscapeError,
    IncludeNotFoundError,
    LimitExceededError,
    PreprocessError,
    SourceDecodeError,
    SourceReadError,
    UsageError,
)


def write(tmp_path, files: dict[str, str | bytes]):
    for name, text in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(text if isinstance(text, bytes) else text.encode())
    return tmp_path


def origin_of(unit, text: str):
    """(file name, line) of the unique output line that contains ``text``."""
    hits = [k for k, line in enumerate(unit.lines, 1) if text in line]
    assert len(hits) == 1, (text, hits, unit.text)
    path, line = unit.locate(hits[0])
    return os.path.basename(path), line


def test_nested_includes_map_every_line(tmp_path):
    write(tmp_path, {
        "main.frag": "#version 330\n// c\n#include \"a.glsl\"\nfloat m;\n#include \"sub/b.glsl\"\nvoid main(){}\n",
        "a.glsl": "float a1;\n\nfloat a3;\n",
        "sub/b.glsl": "#include \"c.glsl\"\nfloat b2;\n",
        "sub/c.glsl": "float c1;\n",
    })
    u = preprocess(tmp_path / "main.frag")
    assert origin_of(u, "a1") == ("a.glsl", 1)
    assert origin_of(u, "a3") == ("a.glsl", 3)
    assert origin_of(u, "float m") == ("main.frag", 4)
    assert origin_of(u, "c1") == ("c.glsl", 1)
    assert origin_of(u, "b2") == ("b.glsl", 2)
    assert origin_of(u, "main()") == ("main.frag", 6)
    o = u.origin(u.lines.index("float c1;") + 1)
    assert [(os.path.basename(p), l) for p, l in o.included_from] == [("b.glsl", 1), ("main.frag", 5)]


def test_include_roots_order_and_angle_form(tmp_path):
    write(tmp_path, {
        "src/main.frag": "#include <lib.glsl>\n#include \"lib2.glsl\"\n",
        "r1/lib.glsl": "float r1;\n", "r2/lib.glsl": "float r2;\n", "r2/lib2.glsl": "float r2b;\n",
        "src/lib.glsl": "float local;\n",
    })
    u = preprocess(tmp_path / "src/main.frag", include_dirs=[tmp_path / "r1", tmp_path / "r2"])
    assert "float r1;" in u.lines and "float r2b;" in u.lines and "float local;" not in u.lines


def test_pragma_once_guard_idiom_and_diamond(tmp_path):
    write(tmp_path, {
        "main.frag": '#include "l.glsl"\n#include "r.glsl"\n#include "p.glsl"\n#include "p.glsl"\n',
        "l.glsl": '#include "g.glsl"\nfloat l;\n', "r.glsl": '#include "g.glsl"\nfloat r;\n',
        "g.glsl": "// guard\n#ifndef G_GLSL\n#define G_GLSL\nfloat g;\n#endif\n",
        "p.glsl": "#pragma once\nfloat p;\n",
    })
    pp = Preprocessor()
    u = pp.preprocess(str(tmp_path / "main.frag"))
    assert u.lines.count("float g;") == 1 and u.lines.count("float p;") == 1
    assert not any("pragma" in line for line in u.lines)


@pytest.mark.parametrize("files,chain", [
    ({"a.glsl": '#include "b.glsl"\n', "b.glsl": "float x;\n#include \"a.glsl\"\n"},
     "a.glsl:1 -> b.glsl:2 -> a.glsl"),
    ({"a.glsl": '// self\n#include "a.glsl"\n'}, "a.glsl:2 -> a.glsl"),
])
def test_cycles_print_the_chain_fast(tmp_path, files, chain):
    write(tmp_path, files)
    t0 = time.perf_counter()
    with pytest.raises(IncludeCycleError) as err:
        preprocess(tmp_path / "a.glsl")
    assert time.perf_counter() - t0 < 0.05
    assert chain in str(err.value).replace(str(tmp_path) + os.sep, "")


def test_missing_include_names_the_site(tmp_path):
    write(tmp_path, {"a.frag": '#include "b.glsl"\n', "b.glsl": '\n\n#include "nope.glsl"\n'})
    with pytest.raises(IncludeNotFoundError) as err:
        preprocess(tmp_path / "a.frag")
    text = str(err.value)
    assert "b.glsl:3" in text and "nope.glsl" in text and "included from" in text and "a.frag:1" in text


def test_include_escaping_roots(tmp_path):
    write(tmp_path, {"root/a.frag": '#include "../secret.glsl"\n', "secret.glsl": "x\n",
                     "root/b.frag": '#include "link.glsl"\n'})
    os.symlink(tmp_path / "secret.glsl", tmp_path / "root/link.glsl")
    for name in ("a.frag", "b.frag"):
        with pytest.raises(IncludeEscapeError):
            preprocess(tmp_path / "root" / name)


def test_include_directory_and_bad_forms(tmp_path):
    write(tmp_path, {"a.frag": '#include "d"\n', "d/x": "", "b.frag": '#include "unterminated\n',
                     "c.frag": "#include nothing\n"})
    for name, text in (("a.frag", "directory"), ("b.frag", "unterminated"), ("c.frag", "expects")):
        with pytest.raises(PreprocessError, match=text):
            preprocess(tmp_path / name)


def test_include_inside_comment_and_inactive_branch_is_not_resolved(tmp_path):
    write(tmp_path, {"a.frag": '/*\n#include "x.glsl"\n*/\n#if 0\n#include "y.glsl"\n#endif\n'
                               '// #include "z.glsl"\nfloat ok;\n'})
    u = preprocess(tmp_path / "a.frag")
    assert "float ok;" in u.lines


def test_conditionals_evaluate_like_glsl(tmp_path):
    src = ("#define A 3\n#define F(x, y) ((x) * (y))\n"
           "#if F(A, 2) == 6 && defined(A) && !defined B\nfloat t1;\n#endif\n"
           "#if (-7 / 2) == -3 && (-7 % 2) == -1 && (1 << 31) < 0 && 0x10 == 020\nfloat t2;\n#endif\n"
           "#if UNDEFINED_NAME == 0\nfloat t3;\n#elif 1\nfloat no1;\n#else\nfloat no2;\n#endif\n"
           "#ifdef A\n#  if A > 5\nfloat no3;\n#  elif A > 2\nfloat t4;\n#  endif\n#endif\n")
    write(tmp_path, {"a.frag": src})
    u = preprocess(tmp_path / "a.frag")
    assert [l for l in u.lines if l.startswith("float")] == ["float t1;", "float t2;", "float t3;", "float t4;"]
    assert not any(l.startswith(("#if", "#elif", "#else", "#endif")) for l in u.lines)


def test_unknown_target_macros_keep_their_branches(tmp_path):
    src = "#ifdef GL_ES\nprecision highp float;\n#elif SSAO\nfloat s;\n#else\nfloat n;\n#endif\n"
    write(tmp_path, {"a.frag": src})
    u = preprocess(tmp_path / "a.frag", defines={"SSAO": "1"})
    body = [l for l in u.lines if not l.startswith("#define")]
    assert body == ["#ifdef GL_ES", "precision highp float;", "#else", "float s;", "#endif"]
    es = preprocess(tmp_path / "a.frag", defines={"SSAO": "0"}, target="es300")
    assert es.lines == ["#version 300 es", "#define SSAO 0", "precision highp float;"]
    gl = preprocess(tmp_path / "a.frag", defines={"SSAO": "0"}, target="gl330")
    assert gl.lines[-1] == "float n;"
    caller = preprocess(tmp_path / "a.frag", defines={"SSAO": "1"}, unknown=["SSAO"], target="gl330")
    assert "#elif SSAO" not in caller.lines and "#if SSAO" in caller.lines


def test_elif_chain_with_unknown_in_the_middle(tmp_path):
    src = "#if 0\nfloat a;\n#elif GL_ES\nfloat b;\n#elif 1\nfloat c;\n#else\nfloat d;\n#endif\n"
    write(tmp_path, {"a.frag": src})
    u = preprocess(tmp_path / "a.frag")
    assert u.lines == ["#if GL_ES", "float b;", "#else", "float c;", "#endif"]
    assert u.locate(1)[1] == 3 and u.locate(3)[1] == 5


def test_define_injection_after_version_and_extension_block(tmp_path):
    write(tmp_path, {"a.frag": "// leading comment\n#version 330\n#extension GL_ARB_x : enable\n"
                               "\n#extension GL_GOOGLE_include_directive : require\nfloat x;\n",
                     "b.frag": "float y;\n"})
    u = preprocess(tmp_path / "a.frag", defines={"A": "1", "B": "2"})
    assert u.lines[:4] == ["#version 330", "#extension GL_ARB_x : enable", "", "#define A 1"]
    assert "#define B 2" in u.lines and not any("GOOGLE" in l for l in u.lines)
    assert u.locate(4) == ("<-D A=1>", 0) and u.origin(4).injected == "-D A=1"
    assert origin_of(u, "float x") == ("a.frag", 6)
    b = preprocess(tmp_path / "b.frag", defines={"A": "1"}, target="es300")
    assert b.lines == ["#version 300 es", "#define A 1", "float y;"]
    assert b.origin(1).injected == "version"


@pytest.mark.parametrize("name", ["GL_FOO", "A__B", "__X", "1A", "a-b"])
def test_reserved_define_names_are_refused(tmp_path, name):
    write(tmp_path, {"a.frag": "float x;\n"})
    with pytest.raises(UsageError):
        preprocess(tmp_path / "a.frag", defines={name: "1"})


def test_es_requires_defined_macros_in_if(tmp_path):
    write(tmp_path, {"a.frag": "#if FEATURE\nfloat x;\n#endif\n#if defined(X) && X\n#endif\n#if 0 && Y\n#endif\n"})
    with pytest.raises(PreprocessError, match="FEATURE"):
        preprocess(tmp_path / "a.frag", target="es300")
    assert "float x;" not in preprocess(tmp_path / "a.frag", target="gl330").lines
    assert "float x;" in preprocess(tmp_path / "a.frag", target="es300", defines={"FEATURE": "1"}).lines


def test_version_conflict_and_misplaced_version(tmp_path):
    write(tmp_path, {"a.frag": "#version 330\nfloat x;\n", "b.frag": "float x;\n#version 330\n",
                     "c.frag": '#include "v.glsl"\n', "v.glsl": "#version 330\n"})
    with pytest.raises(UsageError, match="es300"):
        preprocess(tmp_path / "a.frag", target="es300")
    for name in ("b.frag", "c.frag"):
        with pytest.raises(PreprocessError, match="#version"):
            preprocess(tmp_path / name)


def test_crlf_bom_tabs_continuations_and_multiline_comments_keep_lines(tmp_path):
    src = ("\ufeff#version 330\r\n#define LONG 1 + \\\r\n  2\r\n/* multi\r\nline */\r\n"
           "\tfloat x; /* open\r\n still */ float y;\r\nfloat z;\r\n")
    write(tmp_path, {"a.frag": src.encode("utf-8")})
    u = preprocess(tmp_path / "a.frag")
    assert u.lines[0] == "#version 330"
    assert origin_of(u, "float x;") == ("a.frag", 6)
    assert origin_of(u, "float y;") == ("a.frag", 7)
    assert origin_of(u, "float z;") == ("a.frag", 8)
    assert origin_of(u, "  2") == ("a.frag", 3)


def test_a_comment_opened_on_a_directive_line_joins_the_line_that_closes_it(tmp_path):
    """C's phase 3 (and Mesa, glslang): the comment is one space, so the directive goes on."""
    write(tmp_path, {"a.frag": '#include "b.glsl" /* about\nthe include */\nfloat after;\n',
                     "b.glsl": "float b;\n",
                     "c.frag": '#include "b.glsl" /* about\nthe include */ float after;\n',
                     "d.frag": "#define Q 1\n#if Q /* a comment that\nspans lines */ == 2\nint two;\n#else\n"
                               "int other;\n#endif\n"})
    u = preprocess(tmp_path / "a.frag")
    assert u.lines == ["float b;", "float after;"] and u.locate(2) == (str(tmp_path / "a.frag"), 3)
    with pytest.raises(PreprocessError, match=r"extra content after the file name in #include "
                                              r"\"b.glsl\": 'float after;'"):
        preprocess(tmp_path / "c.frag")
    assert preprocess(tmp_path / "d.frag").lines == ["#define Q 1", "int other;"]


def test_continued_line_comment_hides_the_next_directive(tmp_path):
    write(tmp_path, {"a.frag": '// comment \\\n#include "nope.glsl"\nfloat ok;\n'})
    assert "float ok;" in preprocess(tmp_path / "a.frag").lines


def test_a_sources_own_line_directive_is_neutralised_and_line_keeps_its_meaning(tmp_path):
    """Every driver line stays unique: the origin map, not #line, says where a line came from."""
    write(tmp_path, {"a.frag": "#version 330\n#line 100\nfloat a = float(__LINE__);\nfloat b;\n",
                     "b.frag": "#version 150\n#line 100\nint a = __LINE__;\n",
                     "c.frag": "#version 330\n#if 0\nint removed;\n#endif\nconst int L = __LINE__;\n"})
    u = preprocess(tmp_path / "a.frag")
    assert u.lines == ["#version 330", "// #line 100", "float a = float(100);", "float b;"]
    assert u.locate(4) == (str(tmp_path / "a.frag"), 4) and u.line_directives == ()
    assert u.origin(2).injected == "#line, neutralised" and u.locate(2) == (str(tmp_path / "a.frag"), 2)
    v = preprocess(tmp_path / "b.frag")  # below 330 the line after '#line N' is N + 1
    assert v.lines[-1] == "int a = 101;"
    # removed lines and injected defines do not move __LINE__ (it was 2 in the flattened text)
    w = preprocess(tmp_path / "c.frag", defines={"X": "1"})
    assert w.lines[-1] == "const int L = 5;"


@pytest.mark.parametrize("src,match", [
    ("#endif\n", "#endif without #if"), ("#else\n", "#else without #if"),
    ("#if 1\n#else\n#elif 1\n#endif\n", "#elif after #else"),
    ("#if 1\n#else\n#else\n#endif\n", "#else after #else"),
    ("#if 1\nfloat x;\n", "without #endif"), ("/* open\nfloat x;\n", "unterminated"),
    ("#if 1 +\n#endif\n", "ends too early"), ("#if 1 / 0\n#endif\n", "division by zero"),
    ("#define A 1\n#define A 2\n", "redefined"), ("#if\n#endif\n", "no expression"),
    ("#if 1 ? 2 : 3\n#endif\n", "unexpected"), ("#ifdef\n#endif\n", "exactly one"),
])
def test_bad_directives_give_one_clear_error(tmp_path, src, match):
    write(tmp_path, {"a.frag": src})
    with pytest.raises(PreprocessError, match=match) as err:
        preprocess(tmp_path / "a.frag")
    assert "a.frag:" in str(err.value)


def test_non_utf8_names_file_and_line(tmp_path):
    write(tmp_path, {"a.frag": b"float a;\nfloat \xff;\n"})
    with pytest.raises(SourceDecodeError, match=r"a\.frag:2:7"):
        preprocess(tmp_path / "a.frag")


def test_empty_file_and_missing_top_file(tmp_path):
    write(tmp_path, {"e.frag": ""})
    assert preprocess(tmp_path / "e.frag").text == "\n"
    with pytest.raises(SourceReadError):
        preprocess(tmp_path / "missing.frag")


def test_deep_chain_stops_at_the_depth_limit_fast(tmp_path):
    n = 10_000
    for k in range(n):
        (tmp_path / f"f{k}.glsl").write_text(f'#include "f{k + 1}.glsl"\n')
    (tmp_path / f"f{n}.glsl").write_text("float end;\n")
    t0 = time.perf_counter()
    with pytest.raises(LimitExceededError, match="depth exceeds 64") as err:
        preprocess(tmp_path / "f0.glsl")
    assert time.perf_counter() - t0 < 1.0
    assert "more" in str(err.value)  # the chain is shown, shortened in the middle


def test_include_bomb_fails_fast(tmp_path):
    for k in range(40):
        (tmp_path / f"b{k}.glsl").write_text(f'#include "b{k + 1}.glsl"\n#include "b{k + 1}.glsl"\n')
    (tmp_path / "b40.glsl").write_text("float " + "x" * 200 + ";\n")
    times = []
    for _ in range(3):   # the best of three: a shared machine's stall is not the preprocessor's
        t0 = time.perf_counter()
        with pytest.raises(LimitExceededError, match="include bomb"):
            preprocess(tmp_path / "b0.glsl")
        times.append(time.perf_counter() - t0)
    assert min(times) < 1.0


def test_file_size_limit(tmp_path):
    from shaderkit import Limits
    write(tmp_path, {"a.frag": "float x;\n" * 1000})
    with pytest.raises(LimitExceededError, match="file size"):
        preprocess(tmp_path / "a.frag", limits=Limits(max_file_bytes=100))


def test_warm_cache_reads_nothing_and_sees_edits(tmp_path):
    write(tmp_path, {"a.frag": '#include "b.glsl"\n', "b.glsl": "float b;\n"})
    pp = Preprocessor()
    pp.preprocess(str(tmp_path / "a.frag"))
    reads = pp.cache.reads
    pp.preprocess(str(tmp_path / "a.frag"))
    assert pp.cache.reads == reads
    (tmp_path / "b.glsl").write_text("float b2;  \n")
    assert "float b2;  " in pp.preprocess(str(tmp_path / "a.frag")).lines


def test_pragma_once_inside_unknown_branch_gets_a_driver_guard(tmp_path):
    write(tmp_path, {"a.frag": '#ifdef GL_ES\n#include "p.glsl"\n#endif\n#include "p.glsl"\n',
                     "p.glsl": "#pragma once\nfloat p;\n"})
    u = preprocess(tmp_path / "a.frag")
    assert u.lines.count("float p;") == 2
    guards = [l for l in u.lines if l.startswith("#ifndef SHADERKIT_ONCE_")]
    assert len(guards) == 2 and guards[0] == guards[1]


def test_effective_defines_and_canonical_hash(tmp_path):
    write(tmp_path, {"a.frag": "#version 330\n// note\n#if SSAO\nfloat s;\n#endif\nint k = LEVEL;\n",
                     "b.frag": "#version 330\n/* other note */\n#if SSAO\nfloat s;\n#endif\nint k = LEVEL;\n"})
    a = preprocess(tmp_path / "a.frag", defines={"SSAO": "0", "UNUSED": "1", "LEVEL": "2"})
    b = preprocess(tmp_path / "b.frag", defines={"SSAO": "0", "UNUSED": "7", "LEVEL": "2"})
    # SSAO only decided a conditional we resolved: its define line cannot matter to the driver
    assert a.effective_defines == {"LEVEL": "2"} and "SSAO" in a.tested
    assert a.canonical_hash == b.canonical_hash
    c = preprocess(tmp_path / "a.frag", defines={"SSAO": "0", "LEVEL": "3"})
    assert c.canonical_hash != a.canonical_hash


def test_output_size_limit_with_few_includes(tmp_path):
    for k in range(12):
        (tmp_path / f"b{k}.glsl").write_text(f'#include "b{k + 1}.glsl"\n#include "b{k + 1}.glsl"\n')
    (tmp_path / "b12.glsl").write_text("float x;\n" * 5000)  # 45 KB, 4096 copies: 184 MB
    t0 = time.perf_counter()
    with pytest.raises(LimitExceededError, match="flattened output exceeds 16777216 bytes"):
        preprocess(tmp_path / "b0.glsl")
    assert time.perf_counter() - t0 < 1.0
