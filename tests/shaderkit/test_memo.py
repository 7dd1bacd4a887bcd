"""The expansion memo never changes a result: a long-lived Preprocessor (replaying include walks)
gives exactly what a fresh one gives, text, origin map and bookkeeping, on random projects."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shaderkit import Preprocessor
from shaderkit.errors import ShaderkitError

LIBS = ["a.glsl", "b.glsl", "c.glsl", "d.glsl"]
LINES = st.sampled_from([
    "float v{k} = 1.0;", "#define A 1", "#define B 2", "#undef A", "#undef B", "#pragma once",
    "#if A\nfloat ia{k};\n#endif", "#ifdef B\nfloat ib{k};\n#else\nfloat nb{k};\n#endif",
    "#if defined(A) && B > 1\nfloat ab{k};\n#endif", "#ifdef GL_ES\nprecision highp float;\n#endif",
    '#include "{lib}"', "/* multi\nline */", "#line 40",
    "#undef H\n#define H (__LINE__ + A)", "int h{k} = H;", "#define AT(x) (x + __LINE__)", "int at{k} = AT(\nH);",
])
SHARED = Preprocessor()  # lives across examples: files are rewritten, so replays must notice


@st.composite
def projects(draw):
    files = {}
    for k, name in enumerate(LIBS):
        lines = []
        for j, line in enumerate(draw(st.lists(LINES, max_size=6))):
            lib = draw(st.sampled_from(LIBS[k + 1:] or ["missing.glsl"]))  # a DAG, or a missing file
            lines.append(line.format(k=f"{k}_{j}", lib=lib))
        if draw(st.booleans()):
            guard = name.replace(".", "_").upper()
            lines = [f"#ifndef {guard}", f"#define {guard}", *lines, "#endif"]
        files[name] = "\n".join(lines) + "\n"
    top = [f'#include "{lib}"' for lib in draw(st.lists(st.sampled_from(LIBS), max_size=5))]
    files["main.frag"] = "\n".join(top + ["void main() {}"]) + "\n"
    defines = draw(st.dictionaries(st.sampled_from(["A", "B", "C"]), st.sampled_from(["0", "1", "2"]),
                                   max_size=2))
    return files, defines, draw(st.sampled_from([None, "gl330", "es300"]))


def outcome(pp, path, defines, target):
    try:
        u = pp.preprocess(path, defines=defines, target=target)
    except ShaderkitError as err:
        return ("error", str(err))
    return (u.text, u.origin_map.to_json(), sorted(u.tested), u.files, u.line_directives,
            sorted(set(u.probes)), sorted(u.sources), u.line_macros, u.line_positions, u.line_unknown)


@pytest.mark.slow
@settings(max_examples=250, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(projects())
def test_replayed_walks_equal_fresh_walks(tmp_path, project):
    files, defines, target = project
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    path = str(tmp_path / "main.frag")
    for variant in itertools.islice([defines, {}, {"A": "1"}, defines], 4):
        assert outcome(SHARED, path, variant, target) == outcome(Preprocessor(), path, variant, target)


def test_the_memo_replays(tmp_path):
    (tmp_path / "lib.glsl").write_text("#ifndef LIB\n#define LIB\nfloat lib;\n#endif\n")
    (tmp_path / "main.frag").write_text('#include "lib.glsl"\nvoid main() {}\n')
    pp = Preprocessor()
    first = pp.preprocess(str(tmp_path / "main.frag"), defines={"X": "1"})
    assert not pp.expansions  # a one-off walk records nothing
    assert pp.preprocess(str(tmp_path / "main.frag"), defines={"X": "1"}) is first  # nothing changed
    pp.preprocess(str(tmp_path / "main.frag"), defines={"X": "3"})
    assert pp.expansions  # the second walk of the file recorded it
    second = pp.preprocess(str(tmp_path / "main.frag"), defines={"X": "2"})
    assert second.text == first.text.replace("X 1", "X 2")
    (tmp_path / "lib.glsl").write_text("#ifndef LIB\n#define LIB\nfloat lib2;\n#endif\n")
    assert "float lib2;" in pp.preprocess(str(tmp_path / "main.frag")).lines
