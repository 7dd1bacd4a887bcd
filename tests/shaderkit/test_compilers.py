"""Real compilers (Mesa through moderngl, glslangValidator): errors land on the original line."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from shaderkit import compilers
from shaderkit.compilers import CompileResult, GlslangCompiler, MesaCompiler, compile_units, partner_source
from shaderkit.diagnostics import format_text
from shaderkit.errors import CompilerUnavailableError, UsageError
from shaderkit.origin import OriginMap
from shaderkit.preprocess import preprocess
from shaderkit.unit import Unit

LIGHT = """\
float light(vec3 n) {
    return max(dot(n, sun_dir), 0.0);
}
"""

MAIN = """\
#version 330
#include "lib/light.glsl"
out vec4 color;
void main() {
    color = vec4(light(vec3(0.0, 0.0, 1.0)));
}
"""

CASES = {
    # name: (fragment source, (line, mesa column, glslang column) of the first error)
    "type": ("#version 330\nout vec4 color;\nvoid main() {\n    float h = vec3(1.0);\n"
             "    color = vec4(h);\n}\n", (4, 5, 13)),
    "syntax": ("#version 330\nout vec4 color;\nvoid main() {\n    color = vec4(1.0) +;\n}\n",
               (4, 24, None)),
    "error": ("#version 330\nout vec4 color;\nvoid main() {\n  #error unsupported mode\n}\n",
              (4, 3, 3)),
    "es-int-float": ("#version 300 es\nprecision mediump float;\nout vec4 color;\nvoid main() {\n"
                     "    float height = 1.0;\n    color = vec4(height > 60);\n}\n", (6, 18, 25)),
}

LINK_VS = "#version 330\nout vec3 v_normal;\nvoid main() {\n    gl_Position = vec4(0.0);\n" \
          "    v_normal = vec3(0.0);\n}\n"
LINK_FS = "#version 330\nin vec4 v_normal;\nout vec4 color;\nvoid main() { color = v_normal; }\n"


def write(tmp_path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def unit_of(tmp_path, name: str, text: str, **options) -> Unit:
    write(tmp_path, {name: text})
    return preprocess(str(tmp_path / name), **options)


def first_error(result: CompileResult):
    assert not result.ok
    errors = [d for d in result.diagnostics if d.severity == "error" and d.path]
    assert errors, format_text(result.diagnostics)
    return errors[0]


@pytest.fixture
def mesa(gl_context):
    assert gl_context.error == "GL_NO_ERROR"
    yield MesaCompiler(gl_context)
    assert gl_context.error == "GL_NO_ERROR"


@pytest.fixture
def glslang(glslang_validator):
    return GlslangCompiler(glslang_validator)


# -- Mesa ---------------------------------------------------------------------------------------
def test_mesa_undeclared_in_include(mesa, tmp_path):
    write(tmp_path, {"lib/light.glsl": LIGHT})
    unit = unit_of(tmp_path, "main.frag", MAIN)
    result = mesa.compile({"fragment": unit})
    d = first_error(result)
    assert (d.path, d.line, d.column) == (str(tmp_path / "lib/light.glsl"), 2, 23)
    assert d.message == "`sun_dir' undeclared" and d.stage == "fragment"
    assert d.included_from == ((str(tmp_path / "main.frag"), 2),)
    assert result.seconds > 0
    text = format_text(result.diagnostics)
    assert "    return max(dot(n, sun_dir), 0.0);\n" + " " * 26 + "^\n" in text
    assert "included from" in text


@pytest.mark.parametrize("case", sorted(CASES))
def test_mesa_error_kinds(mesa, tmp_path, case):
    source, (line, column, _) = CASES[case]
    d = first_error(mesa.compile({"fragment": unit_of(tmp_path, "f.frag", source)}))
    assert (os.path.basename(d.path), d.line, d.column) == ("f.frag", line, column)


def test_mesa_injected_define_and_column(mesa, tmp_path):
    src = "#version 330\nout vec4 color;\nvoid main() {\n\tcolor = vec4(TINT) + vec4(oops);\n}\n"
    unit = unit_of(tmp_path, "t.frag", src, defines={"TINT": "0.25, 0.5, 1.0, 1.0"})
    d = first_error(mesa.compile({"fragment": unit}))
    assert (d.line, d.column, d.message) == (4, 28, "`oops' undeclared")


def test_mesa_live_columns_match_the_recorded_fixture(mesa):
    """Tabs, comments, object and function macros, a comment over two lines: exact columns."""
    logs = Path(__file__).resolve().parent.parent / "data" / "logs"
    unit = preprocess(str(logs / "mesa-columns.frag"))
    result = mesa.compile({"fragment": unit})
    assert [(d.line, d.column) for d in result.diagnostics] == [
        (6, 18), (6, 13), (7, 23), (7, 18), (7, 10), (8, 38), (8, 33), (8, 25),
        (9, 42), (9, 37), (9, 11), (11, 34), (11, 29)]


@pytest.mark.parametrize("backend", ["mesa", "glslang"])
def test_injected_version_and_defines(backend, request, tmp_path):
    compiler = request.getfixturevalue(backend)
    src = "precision mediump float;\nout vec4 color;\nvoid main() {\n    color = vec4(nope);\n}\n"
    unit = unit_of(tmp_path, "n.frag", src, target="es300", defines={"QUALITY": "2"})
    assert unit.text.startswith("#version 300 es\n")
    d = first_error(compiler.compile({"fragment": unit}))
    assert (os.path.basename(d.path), d.line, d.column) == ("n.frag", 4, 18)


def test_mesa_link_error_points_at_declarations(mesa, tmp_path):
    vs = unit_of(tmp_path, "p.vert", LINK_VS)
    fs = unit_of(tmp_path, "p.frag", LINK_FS)
    result = mesa.compile({"vertex": vs, "fragment": fs})
    assert not result.ok
    error, note = result.diagnostics
    assert (os.path.basename(error.path), error.line, error.column) == ("p.frag", 2, 9)
    assert "v_normal" in error.message and error.severity == "error"
    assert (os.path.basename(note.path), note.line, note.column, note.severity) == (
        "p.vert", 2, 10, "note")


def test_mesa_each_broken_stage_reports(mesa, tmp_path):
    vs = unit_of(tmp_path, "b.vert", "#version 330\nvoid main() {\n    gl_Position = vec4(qq);\n}\n")
    fs = unit_of(tmp_path, "b.frag", CASES["syntax"][0])
    result = mesa.compile({"vertex": vs, "fragment": fs})
    located = {(os.path.basename(d.path), d.line, d.column) for d in result.diagnostics if d.path}
    assert ("b.vert", 3, 24) in located and ("b.frag", 4, 24) in located


def test_mesa_lone_stages_and_good_programs(mesa, tmp_path):
    vs = unit_of(tmp_path, "ok.vert", LINK_VS)
    fs = unit_of(tmp_path, "ok.frag", LINK_FS.replace("vec4 v_normal", "vec3 v_normal")
                 .replace("color = v_normal", "color = vec4(v_normal, 1.0)"))
    assert mesa.compile({"vertex": vs}).ok
    assert mesa.compile({"fragment": fs}).ok
    result = mesa.compile({"vertex": vs, "fragment": fs})
    assert result.ok and result.diagnostics == []
    es = unit_of(tmp_path, "ok-es.frag", CASES["es-int-float"][0].replace("> 60", "> 60.0"))
    assert mesa.compile({"fragment": es}).ok


def test_mesa_geometry_and_compute(mesa, tmp_path):
    geom = unit_of(tmp_path, "g.geom", "#version 330\nlayout(points) in;\n"
                   "layout(points, max_vertices = 1) out;\nvoid main() {\n  EmitVertex(); bad_g;\n}\n")
    d = first_error(mesa.compile({"geometry": geom}))
    assert (d.line, d.column, d.stage) == (5, 17, "geometry")
    comp = unit_of(tmp_path, "c.comp", "#version 430\nlayout(local_size_x = 1) in;\n"
                   "void main() {\n    bad_c;\n}\n")
    d = first_error(mesa.compile({"compute": comp}))
    assert (d.line, d.column, d.stage) == (4, 5, "compute")


def test_partner_errors_never_land_in_the_users_file(mesa, tmp_path, monkeypatch):
    fs = unit_of(tmp_path, "ok.frag", "#version 330\nout vec4 c;\nvoid main() { c = vec4(1.0); }\n")
    monkeypatch.setattr(compilers, "partner_source",
                        lambda stage, version, es: "#version 330\nvoid main() { broken; }\n")
    result = mesa.compile({"fragment": fs})
    assert not result.ok and result.diagnostics
    assert all(d.path is None and d.output_line is None for d in result.diagnostics)
    assert result.diagnostics[0].message.startswith("generated vertex stage: ")


def test_partner_sources_compile(mesa):
    for version, es in [(330, False), (150, False), (120, False), (300, True), (310, True), (100, True)]:
        text = {s: partner_source(s, version, es) for s in ("vertex", "fragment")}
        assert mesa._build(text)[0] is None, (version, es)


def test_mesa_keeps_line_numbers_with_leading_blank_lines(mesa):
    text = "\n\n#version 330\nvoid main() {\n    gl_Position = vec4(qq);\n}\n"
    omap = OriginMap()
    omap.add_source(omap.add_instance("/v.vert", None, 0), 1, 6)
    unit = Unit(text=text, origin_map=omap, path="/v.vert", target=None, version=330, es=False,
                defines={}, files={}, tested=frozenset(), sources={"/v.vert": text.splitlines()})
    d = first_error(mesa.compile({"vertex": unit}))
    assert (d.line, d.column) == (5, 24)


def test_mesa_include_text_in_a_comment(mesa, gl_context, tmp_path):
    unit = unit_of(tmp_path, "c.frag", '#version 330\n// was: #include "old.glsl"\nout vec4 c;\n'
                   "void main() { c = vec4(zz); }\n")
    d = first_error(mesa.compile({"fragment": unit}))
    assert (d.line, d.column) == (4, 24)
    assert "old.glsl" not in gl_context.includes


def test_mesa_context_is_lazy():
    compiler = MesaCompiler()
    assert compiler._ctx is None


def test_bad_stage_names(mesa):
    with pytest.raises(UsageError):
        mesa.compile({"pixel": None})
    with pytest.raises(UsageError):
        mesa.compile({})


# -- glslangValidator ---------------------------------------------------------------------------
def test_glslang_undeclared_in_include(glslang, tmp_path):
    write(tmp_path, {"lib/light.glsl": LIGHT})
    d = first_error(glslang.compile({"fragment": unit_of(tmp_path, "main.frag", MAIN)}))
    assert (d.path, d.line, d.column) == (str(tmp_path / "lib/light.glsl"), 2, 23)
    assert d.included_from == ((str(tmp_path / "main.frag"), 2),)


@pytest.mark.parametrize("case", sorted(CASES))
def test_glslang_error_kinds(glslang, tmp_path, case):
    source, (line, _, column) = CASES[case]
    d = first_error(glslang.compile({"fragment": unit_of(tmp_path, "f.frag", source)}))
    assert (os.path.basename(d.path), d.line, d.column) == ("f.frag", line, column)


def test_glslang_link_error(glslang, tmp_path):
    vs = unit_of(tmp_path, "p.vert", LINK_VS)
    fs = unit_of(tmp_path, "p.frag", LINK_FS)
    result = glslang.compile({"vertex": vs, "fragment": fs})
    error = first_error(result)
    assert (os.path.basename(error.path), error.line, error.column) == ("p.frag", 2, 9)
    assert "Types must match" in error.message
    assert glslang.compile({"vertex": vs, "fragment": fs}, link=False).ok


def test_glslang_batch_is_one_process(glslang, tmp_path, monkeypatch):
    calls = []
    real_run = subprocess.run
    monkeypatch.setattr(compilers.subprocess, "run",
                        lambda *a, **k: calls.append(a) or real_run(*a, **k))
    items = [("fragment", unit_of(tmp_path, f"{name}.frag", src)) for name, (src, _) in CASES.items()]
    items.insert(1, ("vertex", unit_of(tmp_path, "ok.vert", LINK_VS)))
    results = glslang.compile_many(items)
    assert len(calls) == 1
    assert [r.ok for r in results] == [False, True, False, False, False]
    for (stage, unit), result in zip(items, results):
        assert {d.path for d in result.diagnostics if d.path} <= {unit.path}
    for name, result in zip(CASES, [results[0], *results[2:]]):
        assert first_error(result).line == CASES[name][1][0]


def test_glslang_missing(monkeypatch):
    monkeypatch.setattr(compilers.shutil, "which", lambda name: None)
    with pytest.raises(CompilerUnavailableError, match="glslang-tools"):
        GlslangCompiler()


def test_glslang_timeout(tmp_path):
    script = tmp_path / "slow"
    script.write_text("#!/bin/sh\nexec sleep 5\n")
    script.chmod(0o755)
    unit = unit_of(tmp_path, "ok.vert", LINK_VS)
    result = GlslangCompiler(str(script), timeout=0.2).compile({"vertex": unit})
    assert not result.ok and "timed out" in result.diagnostics[0].message


def test_compile_units_backends(gl_context, glslang_validator, tmp_path):
    unit = unit_of(tmp_path, "f.frag", CASES["syntax"][0])
    assert first_error(compile_units({"fragment": unit}, "glslang")).line == 4
    assert first_error(compile_units({"fragment": unit}, "mesa", ctx=gl_context)).column == 24
    with pytest.raises(UsageError):
        compile_units({"fragment": unit}, "d3d")
