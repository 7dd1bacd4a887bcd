"""The command line's contract, through ``python cli.py`` in a subprocess.

Exit codes: 0 ok, 1 shader errors, 2 usage or I/O errors; messages on stderr, never a
traceback.  Each bad input of the issue's list gives one clear error, exit code 1 or 2, in under
a second (Python's start-up included).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from shaderkit.origin import OriginMap
from shaderkit.preprocess import preprocess

ROOT = Path(__file__).resolve().parent.parent
CLI = ROOT / "cli.py"
CORPUS = ROOT / "tests" / "data" / "corpus"
FAST = 1.0        # seconds, wall, for everything that does not compile


@dataclass
class Run:
    rc: int
    out: str
    err: str
    seconds: float

    @property
    def error_lines(self) -> list[str]:
        return [l for l in self.err.splitlines() if re.search(r"(^|: )error: ", l)]


def cli(*args, stdin: str | None = None, timeout: float = 60) -> Run:
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, str(CLI), *map(str, args)], cwd=ROOT, input=stdin,
                          capture_output=True, text=True, timeout=timeout)
    run = Run(proc.returncode, proc.stdout, proc.stderr, time.perf_counter() - start)
    assert "Traceback" not in run.err and "Traceback" not in run.out, run.err
    return run


def write(root: Path, files: dict) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text)


GOOD = "#version 330\nout vec4 color;\nvoid main() {\n    color = vec4(1.0);\n}\n"
GOOD_BOTH = "precision mediump float;\nout vec4 color;\nvoid main() {\n    color = vec4(1.0);\n}\n"


# -- the issue's bad inputs --------------------------------------------------------------------
def _chain(tmp: Path) -> None:
    n = 10_000
    for k in range(n):
        (tmp / f"f{k}.glsl").write_text(f'#include "f{k + 1}.glsl"\n')
    (tmp / f"f{n}.glsl").write_text("float end;\n")
    (tmp / "top.frag").write_text('#version 330\n#include "f0.glsl"\n')


def _bomb(tmp: Path) -> None:
    for k in range(40):
        (tmp / f"b{k}.glsl").write_text(f'#include "b{k + 1}.glsl"\n#include "b{k + 1}.glsl"\n')
    (tmp / "b40.glsl").write_text("float " + "x" * 200 + ";\n")
    (tmp / "top.frag").write_text('#version 330\n#include "b0.glsl"\n')


BAD = {
    # name: (files or a builder, top file, extra args, exit code of preprocess, stderr pattern)
    "cycle": ({"top.frag": '#version 330\n#include "a.glsl"\n', "a.glsl": '#include "b.glsl"\n',
               "b.glsl": "float b;\n#include \"a.glsl\"\n"}, "top.frag", [], 1,
              r"b\.glsl:2: error: include cycle: \S*a\.glsl:1 -> \S*b\.glsl:2 -> \S*a\.glsl$"),
    "self-include": ({"top.frag": '#version 330\nfloat x;\n#include "top.frag"\n'}, "top.frag", [], 1,
                     r"top\.frag:3: error: includes itself: \S*top\.frag:3 -> \S*top\.frag$"),
    "missing-include": ({"top.frag": '#version 330\n#include "lib/a.glsl"\n', "lib/a.glsl": '\n\n#include "nope.glsl"\n'},
                        "top.frag", [], 1,
                        r'lib/a\.glsl:3: error: cannot find include file "nope\.glsl" \(searched .*\)'),
    "escaping-the-roots": ({"src/top.frag": '#version 330\n#include "../secret.glsl"\n', "secret.glsl": "float s;\n"},
                           "src/top.frag", [], 1,
                           r'src/top\.frag:2: error: #include "\.\./secret\.glsl" resolves to .*secret\.glsl, '
                           r"outside every include root"),
    "include-of-a-directory": ({"top.frag": '#version 330\n#include "lib"\n', "lib/x.glsl": ""}, "top.frag", [], 1,
                               r'top\.frag:2: error: #include "lib" names a directory'),
    "non-utf8": ({"top.frag": '#version 330\n#include "latin1.glsl"\n', "latin1.glsl": b"float a;\n// caf\xe9\n"},
                 "top.frag", [], 1, r"latin1\.glsl:2:7: error: not valid UTF-8 \(byte 0xe9\)"),
    "10000-level-chain": (_chain, "top.frag", [], 2,
                          r"f62\.glsl:1: error: include depth exceeds 64: \S*top\.frag:2 -> .* more .* -> \S*f63\.glsl$"),
    "include-bomb": (_bomb, "top.frag", [], 2,
                     r"error: more than 20000 #include expansions \(an include bomb\?"),
    "unterminated-comment": ({"top.frag": "#version 330\nfloat a;\n/* never closed\nvoid main() {}\n"},
                             "top.frag", [], 1, r"top\.frag:3: error: unterminated /\* comment"),
    "unterminated-quote-in-include": ({"top.frag": '#version 330\n#include "lib.glsl\nvoid main() {}\n'},
                                      "top.frag", [], 1,
                                      r'top\.frag:2: error: unterminated file name in #include "lib\.glsl$'),
    "stray-endif": ({"top.frag": "#version 330\nfloat a;\n#endif\n"}, "top.frag", [], 1,
                    r"top\.frag:3: error: #endif without #if"),
    "stray-else": ({"top.frag": "#version 330\n#else\nfloat a;\n"}, "top.frag", [], 1,
                   r"top\.frag:2: error: #else without #if"),
    "elif-after-else": ({"top.frag": "#version 330\n#if 1\n#else\n#elif 1\n#endif\n"}, "top.frag", [], 1,
                        r"top\.frag:4: error: #elif after #else \(the group starts at \S*top\.frag:2\)"),
}


def make_bad(name: str, tmp: Path) -> Path:
    files, top, *_ = BAD[name]
    if callable(files):
        files(tmp)
    else:
        write(tmp, files)
    return tmp / top


def _speed(name: str):
    return []


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_gives_one_clear_error(name, tmp_path):
    _, _, extra, code, pattern = BAD[name]
    top = make_bad(name, tmp_path)
    run = cli("preprocess", top, *extra)
    assert run.rc == code, run.err
    assert run.out == ""
    assert len(run.error_lines) == 1, run.err
    assert re.search(pattern, run.error_lines[0]), run.err


@pytest.mark.parametrize("name", [pytest.param(n, marks=_speed(n)) for n in sorted(BAD)])
def test_bad_input_fails_in_under_a_second(name, tmp_path):
    top = make_bad(name, tmp_path)
    run = cli("preprocess", top)
    assert run.rc in (1, 2)
    assert run.seconds < FAST, f"{run.seconds:.2f} s"


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_through_check(name, tmp_path):
    """check reports the preprocessing error as a diagnostic (exit 1) before any compiler starts."""
    _, _, _, _, pattern = BAD[name]
    top = make_bad(name, tmp_path)
    run = cli("check", top)
    assert run.rc == 1, run.err
    assert len(run.error_lines) == 1, run.err
    assert re.search(pattern.rstrip("$"), run.error_lines[0]), run.err
    assert "checked 0 text(s): 1 error(s)" in run.err
    assert name == "include-bomb" or run.seconds < FAST


def test_missing_include_names_the_including_file_and_the_chain(tmp_path):
    write(tmp_path, {"top.frag": '#version 330\n\n#include "lib/a.glsl"\n', "lib/a.glsl": '#include "gone.glsl"\n'})
    run = cli("preprocess", tmp_path / "top.frag")
    assert run.rc == 1
    head, *rest = run.err.splitlines()
    assert re.search(r"lib/a\.glsl:1: error: cannot find include file \"gone\.glsl\"", head)
    assert re.search(r"included from \S*top\.frag:3$", rest[0]), run.err


# -- usage and I/O errors: exit 2 ----------------------------------------------------------------
USAGE = {
    "no-command": ([], r"usage: shaderkit"),
    "unknown-command": (["frobnicate"], r"invalid choice: 'frobnicate'"),
    "preprocess-without-file": (["preprocess"], r"the following arguments are required: file"),
    "unknown-target": (["preprocess", "{good}", "--target", "gl999"], r"invalid choice: 'gl999'"),
    "reserved-define": (["preprocess", "{good}", "-D", "GL_FOO=1"], r"-D GL_FOO: names starting with GL_"),
    "bad-define-name": (["preprocess", "{good}", "-D", "1abc"], r"-D '1abc': not a valid macro name"),
    "missing-top-file": (["preprocess", "{tmp}/nope.frag"], r"nope\.frag: no such file"),
    "directory-as-top-file": (["preprocess", "{tmp}"], r"is a directory, not a source file"),
    "target-against-version": (["preprocess", "{good}", "--target", "es300"],
                               r"declares '#version 330' but the target is es300"),
    "check-an-include-file": (["check", "{tmp}/lib.glsl"], r"lib\.glsl: not a stage file"),
    "check-missing-file": (["check", "{tmp}/nope.frag"], r"nope\.frag: no such file"),
    "check-bad-format": (["check", "{good}", "--format", "xml"], r"invalid choice: 'xml'"),
    "check-empty-root": (["check", "--root", "{tmp}/empty"], r"no stage files .* under"),
    "remap-missing-log": (["remap", "{good}", "--log", "{tmp}/nope.txt"], r"cannot read \S*nope\.txt"),
    "remap-missing-file": (["remap", "{tmp}/nope.frag", "--log", "{tmp}/log.txt"], r"nope\.frag: no such file"),
    "origin-map-unwritable": (["preprocess", "{good}", "--origin-map", "{tmp}/no/such/dir/map.json"],
                              r"map\.json"),
}


def _usage_marks(name: str):
    return []


@pytest.mark.parametrize("name", [pytest.param(n, marks=_usage_marks(n)) for n in sorted(USAGE)])
def test_usage_and_io_errors_exit_2(name, tmp_path):
    write(tmp_path, {"good.frag": GOOD, "lib.glsl": "float x;\n", "log.txt": "", "empty/readme.txt": ""})
    args = [a.format(good=tmp_path / "good.frag", tmp=tmp_path) for a in USAGE[name][0]]
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, str(CLI), *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert time.perf_counter() - start < FAST
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.returncode == 2, proc.stderr
    assert re.search(USAGE[name][1], proc.stderr), proc.stderr


# -- preprocess and remap on good input -------------------------------------------------------
def test_preprocess_prints_the_text_and_writes_the_origin_map(tmp_path):
    case = CORPUS / "nested_include"
    out = tmp_path / "map.json"
    run = cli("preprocess", case / "main.frag", "-I", case / "lib", "--target", "gl330", "-D", "QUALITY=2",
              "--origin-map", out)
    assert run.rc == 0 and run.err == "" and run.seconds < FAST
    unit = preprocess(case / "main.frag", include_dirs=[case / "lib"], target="gl330", defines={"QUALITY": "2"})
    assert run.out == unit.text
    assert run.out.startswith("#version 330\n#define QUALITY 2\n")
    obj = json.loads(out.read_text(encoding="utf-8"))
    assert obj["target"] == "gl330" and obj["defines"] == {"QUALITY": "2"}
    assert obj["lines"] == len(run.out.splitlines())
    omap = OriginMap.from_json_obj(obj)
    for k in range(1, obj["lines"] + 1):
        assert omap.origin(k) == unit.origin(k)


def test_preprocess_empty_file(tmp_path):
    write(tmp_path, {"e.frag": ""})
    run = cli("preprocess", tmp_path / "e.frag")
    assert (run.rc, run.out, run.err) == (0, "\n", "")
    run = cli("preprocess", tmp_path / "e.frag", "--target", "es300")
    assert (run.rc, run.out) == (0, "#version 300 es\n")


def _out_line(unit, path: Path, line: int) -> int:
    return next(k for k in range(1, len(unit.lines) + 1)
                if (o := unit.origin(k)) and o.path == str(path.resolve()) and o.line == line)


def test_remap_maps_a_recorded_nvidia_log(tmp_path):
    case = CORPUS / "nested_include"
    unit = preprocess(case / "main.frag", include_dirs=[case / "lib"], target="gl330")
    hash_line = _out_line(unit, case / "lib/detail/hash.glsl", 4)
    main_line = _out_line(unit, case / "main.frag", 8)
    log = tmp_path / "nvidia.txt"
    log.write_text(f'0({hash_line}) : error C1008: undefined variable "seed"\n'
                   f'0({main_line}) : error C1008: undefined variable "exposure"\n'
                   f'0({main_line}) : warning C7050: "base" might be used before being initialized\n')
    run = cli("remap", case / "main.frag", "-I", case / "lib", "--target", "gl330", "--log", log)
    assert run.rc == 1 and run.seconds < FAST, run.err
    lines = run.out.splitlines()
    assert re.fullmatch(r"\S*nested_include/lib/detail/hash\.glsl:4:55: error: undefined variable \"seed\"", lines[0])
    assert "    included from tests/data/corpus/nested_include/lib/detail/noise.glsl:2" in lines
    main = [l for l in lines if "main.frag:8:" in l]
    assert [re.sub(r"^\S*nested_include/", "", l) for l in main] == [
        'main.frag:8:30: error: undefined variable "exposure"',
        'main.frag:8:23: warning: "base" might be used before being initialized']
    # the same log on standard input, as JSON
    run = cli("remap", case / "main.frag", "-I", case / "lib", "--target", "gl330", "--format", "json",
              stdin=log.read_text())
    items = json.loads(run.out)
    assert run.rc == 1
    assert [(Path(d["path"]).name, d["line"], d["vendor"]) for d in items] == [
        ("hash.glsl", 4, "nvidia"), ("main.frag", 8, "nvidia"), ("main.frag", 8, "nvidia")]


def test_remap_of_a_clean_log_exits_0(tmp_path):
    write(tmp_path, {"good.frag": GOOD, "warn.txt": "WARNING: 0:2: 'color' : unused\n", "empty.txt": ""})
    run = cli("remap", tmp_path / "good.frag", "--log", tmp_path / "warn.txt")
    assert run.rc == 0 and re.search(r"good\.frag:2:10: warning: 'color' : unused", run.out), run.out
    run = cli("remap", tmp_path / "good.frag", "--log", tmp_path / "empty.txt")
    assert (run.rc, run.out) == (0, "")


def test_remap_other_vendor_formats(tmp_path):
    """One log per vendor format, for one planted error: the same file and line."""
    case = CORPUS / "diamond"
    unit = preprocess(case / "main.frag", target="es300", defines={"QUALITY": "2", "SHADOWS": ""})
    n = _out_line(unit, case / "common.glsl", 5)
    logs = {
        "nvidia": f'0({n}) : error C1008: undefined variable "common_gain"',
        "amd": f"ERROR: 0:{n}: 'common_gain' : undeclared identifier \nERROR: 1 compilation errors.  No code generated.",
        "amd-legacy": f"ERROR: 0:{n}: error(#143) Undeclared identifier: common_gain",
        "apple": f"ERROR: 0:{n}: Use of undeclared identifier 'common_gain'",
        "angle": f"ERROR: 0:{n}: 'common_gain' : undeclared identifier",
        "glslc": f"main.frag:{n}: error: 'common_gain' : undeclared identifier\n1 error generated.",
    }
    for vendor, text in logs.items():
        run = cli("remap", case / "main.frag", "--target", "es300", "-D", "QUALITY=2", "-D", "SHADOWS",
                  "--format", "json", stdin=text + "\n")
        located = [(Path(d["path"]).name, d["line"], d["column"]) for d in json.loads(run.out) if d["path"]]
        assert run.rc == 1 and located == [("common.glsl", 5, 16)], (vendor, run.out)


# -- check on the real compilers -------------------------------------------------------------
@pytest.fixture
def compilers(gl_context, glslang_validator):
    """check runs Mesa and glslangValidator in its own process; skip (or fail under CI) without them."""
    return gl_context, glslang_validator


def test_check_good_input_exits_0(compilers, tmp_path):
    write(tmp_path, {"good.frag": GOOD, "both.frag": GOOD_BOTH})
    run = cli("check", tmp_path / "good.frag")
    assert run.rc == 0, run.err
    assert run.err.strip() == "checked 1 text(s): 0 error(s), 0 warning(s)"
    run = cli("check", tmp_path / "both.frag", "--target", "all")
    assert run.rc == 0, run.err
    assert run.err.strip() == "checked 2 text(s): 0 error(s), 0 warning(s)"


def test_check_shader_errors_exit_1_with_mapped_locations(compilers):
    case = CORPUS / "nested_include"
    run = cli("check", case / "main.frag", "-I", case / "lib")
    assert run.rc == 1, run.err
    where = {re.sub(r"^\S*nested_include/", "", l.split(": error:")[0]) for l in run.error_lines}
    assert {"lib/detail/hash.glsl:4:55", "lib/detail/noise.glsl:6:5", "lib/material.glsl:7:27",
            "main.frag:8:30"} <= where
    assert all(w.split(":")[:2] in (["lib/detail/hash.glsl", "4"], ["lib/detail/noise.glsl", "6"],
                                    ["lib/material.glsl", "7"], ["main.frag", "8"]) for w in where), where
    assert run.out == ""
    assert re.search(r"checked 1 text\(s\): \d+ error\(s\)", run.err)


def test_check_format_json(compilers):
    case = CORPUS / "defines"
    run = cli("check", case / "main.frag", "-D", "MODE=2", "-D", "TINT=vec3(0.5)", "-D", "USE_FOG", "--format", "json")
    assert run.rc == 1
    items = json.loads(run.out)
    assert isinstance(items, list) and items
    errors = {(Path(d["path"]).name, d["line"]) for d in items if d["severity"] == "error"}
    assert errors == {("main.frag", 10), ("main.frag", 12), ("fog.glsl", 3)}
    fog = next(d for d in items if d["path"].endswith("fog.glsl"))
    assert fog["included_from"] == [{"path": str(case / "main.frag"), "line": 6}]
    assert "checked" not in run.out


def test_check_format_github(compilers):
    case = CORPUS / "es_paths"
    run = cli("check", case / "main.frag", "--format", "github")
    assert run.rc == 1
    lines = run.out.splitlines()
    assert lines and all(l.startswith("::") for l in lines), run.out
    assert any(re.match(r"::error file=tests/data/corpus/es_paths/platform\.glsl,line=8,col=12::"
                        r"`desktop_only_missing' undeclared%0A    included from tests/data/corpus/es_paths/main\.frag:3$",
                        l) for l in lines), run.out


def test_check_target_all_runs_both_targets(compilers):
    case = CORPUS / "es_paths"
    run = cli("check", case / "main.frag", "--target", "all", "--format", "json")
    assert run.rc == 1
    items = [d for d in json.loads(run.out) if d["severity"] == "error"]
    assert {(Path(d["path"]).name, d["line"], d["vendor"]) for d in items} >= {
        ("platform.glsl", 8, "mesa"), ("platform.glsl", 4, "glslang")}
    assert {(Path(d["path"]).name, d["line"]) for d in items} == {("platform.glsl", 8), ("platform.glsl", 4)}
    run = cli("check", case / "main.frag", "--target", "all")
    assert "checked 2 text(s)" in run.err


def test_check_link_pair_is_two_stage_files_compiled_alone(compilers):
    """check takes stage files one by one (no linking): the link corpus pair checks clean."""
    case = CORPUS / "link_varying"
    run = cli("check", case / "main.vert", case / "main.frag")
    assert run.rc == 0, run.err
    assert "checked 2 text(s): 0 error(s)" in run.err


@pytest.mark.parametrize("target", ["gl330", "es300"])
def test_check_empty_stage_file_is_one_error(compilers, tmp_path, target):
    write(tmp_path, {"empty.frag": ""})
    run = cli("check", tmp_path / "empty.frag", "--target", target)
    assert run.rc == 1, run.err
    assert len(run.error_lines) == 1, run.err
