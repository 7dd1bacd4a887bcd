"""Log parsing for every vendor format, remapping to original files, and the three printers."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from shaderkit.diagnostics import (
    Diagnostic,
    format_github,
    format_json,
    format_text,
    message_token,
    parse_log,
    remap,
)
from shaderkit.origin import OriginMap
from shaderkit.unit import Unit

LOGS = Path(__file__).resolve().parent.parent / "data" / "logs"


def log(name: str) -> str:
    return (LOGS / name).read_text()


def file_unit(name: str) -> Unit:
    """A Unit that is one file, line for line (as a fixture shader was compiled)."""
    path = str(LOGS / name)
    text = (LOGS / name).read_text()
    return hand_unit(text, [(path, 1, len(text.splitlines()))])


def hand_unit(text: str, runs, instances=None, defines=None, sources=None) -> Unit:
    """runs: (path, first source line, count[, column_offset]) or ("inject", what)."""
    omap = OriginMap()
    index = {}
    for path, parent, site in instances or []:
        index[path] = omap.add_instance(path, index.get(parent), site)
    for run in runs:
        if run[0] == "inject":
            omap.add_injected(run[1])
            continue
        path, start, count, *offset = run
        if path not in index:
            index[path] = omap.add_instance(path, None, 0)
        omap.add_source(index[path], start, count, offset[0] if offset else 0)
    if sources is None:
        sources = {p: text.splitlines() for p in index}
    return Unit(text=text, origin_map=omap, path=next(iter(index), "<none>"), target="gl330",
                version=330, es=False, defines=dict(defines or {}), files={}, tested=frozenset(),
                sources=sources)


def entries(diags):
    return [(d.output_line, d.output_column, d.severity, d.message) for d in diags]


# -- every fixture log ----------------------------------------------------------------------
EXPECTED = {
    "mesa-columns.txt": ("mesa", [
        (6, 15, "error", "`missing' undeclared"),
        (6, 10, "error", "cannot construct `vec4' from a non-numeric data type"),
        (7, 23, "error", "`tabbed' undeclared"),
        (7, 18, "error", "cannot construct `vec4' from a non-numeric data type"),
        (7, 10, "error", "operands to arithmetic operators must be numeric"),
        (8, 23, "error", "`commented' undeclared"),
        (8, 18, "error", "cannot construct `vec4' from a non-numeric data type"),
        (8, 10, "error", "operands to arithmetic operators must be numeric"),
        (9, 67, "error", "`after_macros' undeclared"),
        (9, 62, "error", "cannot construct `vec4' from a non-numeric data type"),
        (9, 10, "error", "operands to arithmetic operators must be numeric"),
        (10, 34, "error", "`after_comment' undeclared"),
        (10, 29, "error", "cannot construct `vec4' from a non-numeric data type")]),
    "mesa-syntax.txt": ("mesa", [(4, 21, "error", "syntax error, unexpected ';'")]),
    "mesa-preprocessor.txt": ("mesa", [(4, 3, "error", "#error   shading mode not supported")]),
    "mesa-warning.txt": ("mesa", [
        (3, 12, "warning", "extension `GL_EXT_not_a_thing' unsupported in fragment shader"),
        (3, 1, "error", "#extension directive is not allowed in the middle of a shader")]),
    "mesa-link.txt": ("mesa", [
        (None, None, "error", "vertex shader output `v_normal' declared as type `vec3', "
                              "but fragment shader input declared as type `vec4'")]),
    "glslang-batch.txt": ("glslang", [
        (4, None, "error", "'missing' : undeclared identifier"),
        (4, None, "error", "'' : compilation terminated"),
        (None, None, "error", "2 compilation errors.  No code generated."),
        (6, None, "error", "'>' :  wrong operand types: no operation '>' exists that takes a "
                           "left-hand operand of type ' temp mediump float' and a right operand of "
                           "type ' const int' (or there is no acceptable conversion)"),
        (6, None, "error", "'' : compilation terminated"),
        (None, None, "error", "2 compilation errors.  No code generated."),
        (3, None, "error", "'#error' : shading mode not supported"),
        (4, None, "error", "'' : compilation terminated"),
        (None, None, "error", "2 compilation errors.  No code generated."),
        (3, None, "error", "'' :  syntax error, unexpected SEMICOLON"),
        (None, None, "error", "1 compilation errors.  No code generated."),
        (2, None, "warning", "'#extension' : extension not supported: GL_EXT_not_a_thing")]),
    "glslang-filename.txt": ("glslang", [
        (8, None, "error", "'missing' : undeclared identifier"),
        (8, None, "error", "'' : compilation terminated"),
        (None, None, "error", "2 compilation errors.  No code generated.")]),
    "glslang-link.txt": ("glslang", [
        (None, None, "error", 'Linking vertex and fragment stages: Types must match:\n'
                              '    vertex stage: " vec3 v_normal"\n'
                              '    fragment stage: " vec4 v_normal"')]),
    "glslc-errors.txt": ("glslc", [
        (4, None, "error", "'missing' : undeclared identifier"),
        (3, None, "error", "'' :  syntax error, unexpected SEMICOLON"),
        (None, None, "error", "#version: ES shaders for SPIR-V require version 310 or higher"),
        (None, None, "error", "3 errors generated.")]),
    "nvidia-errors.txt": ("nvidia", [
        (4, None, "error", 'undefined variable "missing"'),
        (6, None, "error", "syntax error, unexpected ';', expecting \"::\" at token \";\""),
        (9, None, "warning", '"tint" might be used before being initialized')]),
    "amd-errors.txt": ("amd", [
        (4, None, "error", "'missing' : undeclared identifier"),
        (4, None, "error", "'' : compilation terminated"),
        (None, None, "error", "2 compilation errors.  No code generated.")]),
    "amd-legacy-errors.txt": ("amd-legacy", [
        (4, None, "error", "Undeclared identifier: missing"),
        (6, None, "error", 'Syntax error: ";" parse error'),
        (9, None, "warning", "Implicit truncation of vector from size: 4 to size: 3"),
        (None, None, "error", "2 compilation errors.  No code generated")]),
    "intel-errors.txt": ("intel", [
        (4, None, "error", "'missing' : undeclared identifier"),
        (6, None, "error", "'' : syntax error, unexpected SEMICOLON"),
        (2, None, "warning", "'#extension' : extension not supported: GL_EXT_not_a_thing"),
        (None, None, "error", "2 compilation errors.  No code generated.")]),
    "apple-errors.txt": ("apple", [
        (4, None, "error", "Use of undeclared identifier 'missing'"),
        (6, None, "error", "Invalid call of undeclared identifier 'shade'"),
        (2, None, "warning", "Overflow in implicit constant conversion, minimum range for lowp "
                             "float is (-2,2)")]),
    "angle-errors.txt": ("angle", [
        (4, None, "error", "'missing' : undeclared identifier"),
        (6, None, "error", "'>' : wrong operand types - no operation '>' exists that takes a "
                           "left-hand operand of type 'mediump float' and a right operand of type "
                           "'const int' (or there is no acceptable conversion)"),
        (2, None, "warning", "'GL_EXT_not_a_thing' : extension is not supported"),
        (11, None, "error", "'missing' : undeclared identifier"),
        (1, None, "error", "'' : compilation terminated"),
        (None, None, "error", "2 compilation errors.  No code generated.")]),
    "angle-newline-token.txt": ("angle", [
        (7, None, "error", "'SHADE(albedo,\n    normal' : Too few arguments provided for macro 'SHADE'"),
        (9, None, "error", "'missing' : undeclared identifier")]),
}


def test_every_fixture_is_covered():
    checked_elsewhere = ["mesa-types.txt"]    # the long candidate list: see below
    assert sorted([*EXPECTED, *checked_elsewhere]) == sorted(p.name for p in LOGS.glob("*.txt"))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_fixture_log_parses_exactly(name):
    vendor, expected = EXPECTED[name]
    diags = parse_log(log(name), vendor=vendor)
    assert entries(diags) == expected
    assert all(d.vendor == vendor for d in diags)
    for d in diags:
        assert d.raw.strip() and d.raw.split("\n")[0] in log(name)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_autodetect_finds_the_same_entries(name):
    assert entries(parse_log(log(name))) == EXPECTED[name][1]


def test_mesa_candidate_list_becomes_notes():
    diags = parse_log(log("mesa-types.txt"))
    assert entries(diags[:2]) == [
        (4, 2, "error", "initializer of type vec3 cannot be assigned to variable of type float"),
        (5, 10, "error", "no matching function for call to `texture(vec4, vec2)'; candidates are:")]
    notes = diags[2:]
    assert len(notes) == len(log("mesa-types.txt").splitlines()) - 2
    assert {(d.output_line, d.output_column, d.severity) for d in notes} == {(5, 10, "note")}
    assert notes[0].message == "vec4 texture(sampler1D, float)"


def test_codes_and_source_strings():
    nv = parse_log(log("nvidia-errors.txt"))
    assert [d.code for d in nv] == ["C1008", "C0000", "C7050"]
    assert {d.source_string for d in nv} == {0}
    amd = parse_log(log("amd-legacy-errors.txt"))
    assert [d.code for d in amd] == ["#143", "#132", "#402", "#273"]
    assert {d.vendor for d in amd} == {"amd-legacy"}


def test_file_names_in_messages_are_kept():
    assert {d.reported_file for d in parse_log(log("glslang-filename.txt")) if d.output_line} == {
        "shaders/terrain.frag"}
    glslc = parse_log(log("glslc-errors.txt"))
    assert [d.reported_file for d in glslc] == [
        "glslc-undeclared.frag", "glslc-syntax.frag", "glslc-es.frag", None]


def test_noise_is_dropped_and_program_lines_kept():
    diags = parse_log("a.frag\n\nERROR: 0:3: 'x' : undeclared identifier\n\nb.vert\n"
                      "ERROR: Linking vertex stage: Missing entry point: Each stage requires one "
                      "entry point\n\nSome unknown driver chatter\n")
    assert entries(diags) == [
        (3, None, "error", "'x' : undeclared identifier"),
        (None, None, "error", "Linking vertex stage: Missing entry point: Each stage requires one "
                              "entry point"),
        (None, None, "note", "Some unknown driver chatter")]
    assert parse_log("") == [] and parse_log("\n\n") == []


def test_angle_token_with_newline():
    d = parse_log(log("angle-newline-token.txt"))[0]
    assert d.raw == "ERROR: 0:7: 'SHADE(albedo,\n    normal' : Too few arguments provided for macro 'SHADE'"
    assert message_token(d.message) == "SHADE(albedo,\n    normal"
    # an unclosed quote that never closes stays one line
    lone = parse_log("ERROR: 0:2: 'oops\nERROR: 0:3: 'x' : undeclared identifier\n")
    assert entries(lone) == [(2, None, "error", "'oops"),
                             (3, None, "error", "'x' : undeclared identifier")]


@pytest.mark.parametrize("message, token", [
    ("`b' undeclared", "b"),
    ("'foo' : undeclared identifier", "foo"),
    ("'' : compilation terminated", None),
    ("syntax error, unexpected IDENTIFIER", None),
    ("syntax error, unexpected NEW_IDENTIFIER, expecting ',' or ';'", None),
    ("syntax error, unexpected ';'", ";"),
    ("syntax error, unexpected ';', expecting \"::\" at token \";\"", ";"),
    ('undefined variable "missing"', "missing"),
    ("Undeclared identifier: missing", "missing"),
    ("Use of undeclared identifier 'missing'", "missing"),
    ("initializer of type vec3 cannot be assigned to variable of type float", None),
])
def test_message_token(message, token):
    assert message_token(message) == token


# -- remapping --------------------------------------------------------------------------------
def positions(diags):
    return [(os.path.basename(d.path), d.line, d.column) for d in diags]


def test_mesa_columns_recovered_from_real_log():
    """Leading spaces, a tab, a comment, object/function macros, a comment spanning lines."""
    diags = remap(parse_log(log("mesa-columns.txt"), "mesa"), file_unit("mesa-columns.frag"))
    name = "mesa-columns.frag"
    assert positions(diags) == [
        (name, 6, 18), (name, 6, 13),
        (name, 7, 23), (name, 7, 18), (name, 7, 10),
        (name, 8, 38), (name, 8, 33), (name, 8, 25),
        (name, 9, 42), (name, 9, 37), (name, 9, 11),
        (name, 11, 34), (name, 11, 29)]


@pytest.mark.parametrize("name, expected", [
    ("mesa-syntax", [(4, 24)]),
    ("mesa-preprocessor", [(4, 3)]),
    ("mesa-warning", [(3, 12), (3, 1)]),
    ("mesa-types", [(4, 5)] + [(5, 13)] * 50),
])
def test_mesa_other_real_logs(name, expected):
    diags = remap(parse_log(log(name + ".txt"), "mesa"), file_unit(name + ".frag"))
    assert [(d.line, d.column) for d in diags] == expected


def test_glslang_columns_from_the_quoted_token():
    text = log("glslang-batch.txt")
    sections = {"glslang-undeclared.frag": [(4, 18), (4, None), (None, None)],
                "glslang-es.frag": [(6, 25), (6, None), (None, None)],
                "glslang-error.vert": [(3, 1), (4, None), (None, None)]}
    for name, expected in sections.items():
        part = text.split(name + "\n", 1)[1].split("\n\n\n", 1)[0]
        diags = remap(parse_log(part, "glslang"), file_unit(name))
        assert [(d.line, d.column) for d in diags] == expected


MAIN = "/proj/shaders/main.frag"
LIB = "/proj/shaders/lib/light.glsl"
NOISE = "/proj/shaders/lib/noise.glsl"


@pytest.fixture
def chain_unit():
    """#version, an injected -D, noise.glsl inside light.glsl inside main.frag, a shifted line."""
    main_src = ['#version 330', '#include "lib/light.glsl"', 'out vec4 color;', 'void main() {',
                '        color = vec4(light(missing));', '}']
    lib_src = ['#include "noise.glsl"', 'float light(float x) { return x * noise(x); }']
    noise_src = ['float noise(float x) {', '    return fract(x * undefined_k);', '}']
    text = "\n".join(['#version 330', '#define SSAO_ENABLED 1', *noise_src, lib_src[1],
                      'out vec4 color;', 'void main() {', 'color = vec4(light(missing));', '}']) + "\n"
    return hand_unit(
        text,
        [(MAIN, 1, 1), ("inject", "-D SSAO_ENABLED=1"), (NOISE, 1, 3), (LIB, 2, 1), (MAIN, 3, 2),
         (MAIN, 5, 1, 8), (MAIN, 6, 1)],
        instances=[(MAIN, None, 0), (LIB, MAIN, 2), (NOISE, LIB, 1)],
        defines={"SSAO_ENABLED": "1"},
        sources={MAIN: main_src, LIB: lib_src, NOISE: noise_src})


def test_remap_include_chain_injected_and_offset(chain_unit):
    log_text = ("0:4(19): error: `undefined_k' undeclared\n"
                "0:9(20): error: `missing' undeclared\n"
                "0:2(1): warning: something about the define\n"
                "error: program-level trouble\n")
    diags = remap(parse_log(log_text), chain_unit)
    assert [(d.path, d.line, d.column, d.included_from) for d in diags] == [
        (NOISE, 2, 22, ((LIB, 1), (MAIN, 2))),
        (MAIN, 5, 28, ()),
        (None, None, None, ()),
        (None, None, None, ())]
    assert diags[2].injected == "-D SSAO_ENABLED=1"
    assert diags[1].source_text == "        color = vec4(light(missing));"


def test_format_text_shows_line_caret_and_chain(chain_unit, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    log_text = ("0:4(19): error: `undefined_k' undeclared\n"
                "0:2(1): warning: something about the define\n"
                "error: program-level trouble\n")
    text = format_text(remap(parse_log(log_text), chain_unit))
    assert text == (
        "/proj/shaders/lib/noise.glsl:2:22: error: `undefined_k' undeclared\n"
        "        return fract(x * undefined_k);\n"
        "                         ^\n"
        "    included from /proj/shaders/lib/light.glsl:1\n"
        "    included from /proj/shaders/main.frag:2\n"
        "<-D SSAO_ENABLED=1>: warning: something about the define\n"
        "    #define SSAO_ENABLED 1\n"
        "error: program-level trouble\n")
    colored = format_text(remap(parse_log(log_text), chain_unit), color=True)
    assert "\033[1;31merror:" in colored and "\033[1;35mwarning:" in colored


def test_format_text_relative_paths_and_tabs(tmp_path, monkeypatch):
    (tmp_path / "s").mkdir()
    path = str(tmp_path / "s" / "a.frag")
    unit = hand_unit("#version 330\n\tx = y;\n", [(path, 1, 2)])
    monkeypatch.chdir(tmp_path)
    diag = remap([Diagnostic("error", "'y' : undeclared identifier", 2, vendor="glslang")], unit)
    assert format_text(diag) == ("s/a.frag:2:6: error: 'y' : undeclared identifier\n"
                                 "    \tx = y;\n"
                                 "    \t    ^\n")


def test_old_style_injected_define_label():
    unit = hand_unit("#version 330\n#define FOO 2\nvoid main() {}\n",
                     [("/a.vert", 1, 1), ("inject", "define FOO"), ("/a.vert", 2, 1)])
    diag = remap(parse_log("0:2(9): error: bad"), unit)[0]
    assert format_text([diag]).splitlines()[0] == "<-D FOO=2>: error: bad"


def test_unmappable_lines_stay_program_level(chain_unit):
    diags = remap(parse_log("0:99(1): error: past the end\n"), chain_unit)
    assert diags[0].path is None and diags[0].output_line == 99
    assert format_text(diags) == "<output>:99:1: error: past the end\n"


def test_remap_honours_line_directives():
    from shaderkit.unit import LineDirective

    text = "#version 330\nfloat a;\n#line 100\nfloat b = c;\n"
    unit = hand_unit(text, [("/x.frag", 1, 4)])
    unit.line_directives = (LineDirective(3, 100, None),)
    diag = remap(parse_log("ERROR: 0:100: 'c' : undeclared identifier"), unit)[0]
    assert (diag.line, diag.column) == (4, 11)


def test_format_json_is_valid(chain_unit):
    diags = remap(parse_log("0:4(19): error: `undefined_k' undeclared\nerror: link\n"), chain_unit)
    objs = json.loads(format_json(diags))
    assert objs[0]["path"] == NOISE and objs[0]["line"] == 2 and objs[0]["column"] == 22
    assert objs[0]["included_from"] == [{"path": LIB, "line": 1}, {"path": MAIN, "line": 2}]
    assert objs[0]["severity"] == "error" and objs[0]["location"].endswith("noise.glsl:2:22")
    assert objs[1]["path"] is None and objs[1]["location"] is None
    assert json.loads(format_json([])) == []


def test_format_github_escapes(chain_unit, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    diags = remap(parse_log("0:4(19): error: `undefined_k' undeclared\n"), chain_unit)
    diags.append(Diagnostic("warning", "100% wrong\r\nsecond line"))
    diags.append(Diagnostic("note", "at a, b: c", path="/d/x,y:z.frag", line=3))
    out = format_github(diags).splitlines()
    assert out == [
        "::error file=/proj/shaders/lib/noise.glsl,line=2,col=22::`undefined_k' undeclared"
        "%0A    included from /proj/shaders/lib/light.glsl:1%0A    included from /proj/shaders/main.frag:2",
        "::warning::100%25 wrong%0D%0Asecond line",
        "::notice file=/d/x%2Cy%3Az.frag,line=3::at a, b: c"]


def test_preprocessed_unit_maps_into_the_include(tmp_path):
    pre = pytest.importorskip("shaderkit.preprocess")
    (tmp_path / "lib.glsl").write_text("// lib\nfloat shade(float x) {\n    return x * missing;\n}\n")
    (tmp_path / "main.frag").write_text(
        '#version 330\n#include "lib.glsl"\nout vec4 color;\nvoid main() {\n'
        '    color = vec4(shade(1.0)) * float(SSAO_ENABLED);\n}\n')
    unit = pre.preprocess(str(tmp_path / "main.frag"), defines={"SSAO_ENABLED": "1"}, target="gl330")
    out = next(k for k, line in enumerate(unit.lines, 1) if "missing" in line)
    diags = remap(parse_log(f"0:{out}(13): error: `missing' undeclared"), unit)
    assert positions(diags) == [("lib.glsl", 3, 16)]
    assert diags[0].included_from == ((str(tmp_path / "main.frag"), 2),)
    define = unit.define_lines["SSAO_ENABLED"]
    assert format_text(remap(parse_log(f"0:{define}(1): error: x"), unit)).startswith(
        "<-D SSAO_ENABLED=1>: error: x")


def test_format_diagnostics_dispatch():
    from shaderkit.diagnostics import format_diagnostics

    diags = parse_log("error: link failed\n")
    assert format_diagnostics(diags) == "error: link failed\n"
    assert json.loads(format_diagnostics(diags, "json"))[0]["message"] == "link failed"
    assert format_diagnostics(diags, "github") == "::error::link failed\n"
    with pytest.raises(ValueError):
        format_diagnostics(diags, "xml")
