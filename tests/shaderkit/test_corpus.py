"""The planted-error corpus (tests/data/corpus): every planted error maps to its file and line.

The issue's acceptance test: at least 50 planted errors (undeclared identifiers, type errors,
syntax errors, ``#error``, link errors) in nested includes, after injected defines, in CRLF files,
after line continuations and multi-line comments, under ``#version 330``, ``300 es`` and ``150``;
each must map to the exact file and line

- through Mesa (moderngl, llvmpipe),
- through glslangValidator: as ``check`` runs it (it stops at a unit's first error) and with
  ``-C`` (cascading errors) so that every planted error, not only the first, reaches it,
- through a log in each other vendor's documented format (NVIDIA, AMD, AMD legacy, Intel, Apple,
  ANGLE, glslc), written for the line the error has in the flattened text.

What each case compiles and expects is in ``tests/data/corpus/cases.toml``.
"""

from __future__ import annotations

import os
import re
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import pytest

from shaderkit.check import drop_summaries
from shaderkit.compilers import GlslangCompiler, MesaCompiler
from shaderkit.diagnostics import Diagnostic, format_text, message_token, parse_log, remap
from shaderkit.preprocess import preprocess

CORPUS = Path(__file__).resolve().parent.parent / "data" / "corpus"
BACKENDS = ("mesa", "glslang")
KINDS = ("undeclared", "type", "syntax", "directive", "link", "es")
REQUIRED_SITUATIONS = {
    "nested", "guard", "pragma-once", "diamond", "define", "crlf", "continuation", "comment",
    "error-directive", "es-path", "es-only-error", "link", "vertex", "include-roots",
}
_MARKER = re.compile(r"//\s*(ERROR|NOTE):\s*(\w+)?")
_ERROR_DIRECTIVE = re.compile(r"\s*#\s*error\b")


@dataclass(frozen=True)
class Planted:
    case: str
    file: str                      # relative to the case folder
    line: int
    kind: str
    token: str | None
    targets: tuple[str, ...]
    backends: tuple[str, ...]
    via: tuple[str, ...] | None    # the #include chain, innermost first, "file:line"
    column_xfail: tuple[tuple[str, str], ...] = ()

    @property
    def key(self) -> tuple[str, int]:
        return (self.file, self.line)

    def __str__(self) -> str:
        return f"{self.case}/{self.file}:{self.line} ({self.kind})"


@dataclass
class Case:
    name: str
    dir: Path
    stages: dict[str, str]
    include_dirs: list[str]
    defines: dict[str, str]
    targets: list[str]
    situations: list[str]
    errors: list[Planted]
    notes: list[tuple[str, int, tuple[str, ...]]] = field(default_factory=list)
    allow: list[tuple[str, int, tuple[str, ...]]] = field(default_factory=list)

    def planted(self, target: str, backend: str) -> list[Planted]:
        return [p for p in self.errors if target in p.targets and backend in p.backends]

    def expected(self, target: str, backend: str) -> set[tuple[str, int]]:
        return {p.key for p in self.planted(target, backend)}

    def allowed(self, backend: str) -> set[tuple[str, int]]:
        return {(f, n) for f, n, backends in self.allow if backend in backends}

    def expected_notes(self, backend: str) -> set[tuple[str, int]]:
        return {(f, n) for f, n, backends in self.notes if backend in backends}

    def rel(self, path: str) -> str:
        return Path(os.path.relpath(path, os.path.realpath(self.dir))).as_posix()


def _load() -> dict[str, Case]:
    spec = tomllib.loads((CORPUS / "cases.toml").read_text(encoding="utf-8"))["cases"]
    cases = {}
    for name, c in spec.items():
        targets = list(c["targets"])
        errors = [Planted(name, e["file"], e["line"], e["kind"], e.get("token"),
                          tuple(e.get("targets", targets)), tuple(e.get("backends", BACKENDS)),
                          tuple(e["via"]) if "via" in e else None,
                          tuple(sorted(e.get("column_xfail", {}).items())))
                  for e in c["errors"]]
        cases[name] = Case(
            name, CORPUS / name, dict(c["stages"]), list(c.get("include_dirs", [])),
            {k: str(v) for k, v in c.get("defines", {}).items()}, targets, list(c.get("situations", [])),
            errors,
            [(n["file"], n["line"], tuple(n.get("backends", BACKENDS))) for n in c.get("notes", [])],
            [(a["file"], a["line"], tuple(a.get("backends", BACKENDS))) for a in c.get("allow", [])])
    return cases


CASES = _load()
PLANTED = [p for c in CASES.values() for p in c.errors]


@cache
def units_of(name: str, target: str) -> dict:
    case = CASES[name]
    return {stage: preprocess(str(case.dir / path), include_dirs=[str(case.dir / d) for d in case.include_dirs],
                              defines=case.defines, target=None if target == "own" else target)
            for stage, path in case.stages.items()}


def version_of(name: str, target: str) -> str:
    unit = next(iter(units_of(name, target).values()))
    return f"{unit.version}{' es' if unit.es else ''}"


def source_lines(case: Case, file: str) -> list[str]:
    return (case.dir / file).read_bytes().decode("utf-8").splitlines()


def token_column(case: Case, planted: Planted) -> int:
    """1-based column of the planted token's first whole-word occurrence on its line."""
    text = source_lines(case, planted.file)[planted.line - 1]
    return re.search(rf"(?<!\w){re.escape(planted.token)}(?!\w)", text).start() + 1


# -- the real compilers: each (case, target) compiled once per module ---------------------------
def _run_glslang(compiler: GlslangCompiler) -> dict:
    out = {}
    singles = [(c.name, t) for c in CASES.values() for t in c.targets if len(c.stages) == 1]
    items = [next(iter(units_of(n, t).items())) for n, t in singles]
    for key, result in zip(singles, compiler.compile_many(items)):   # one process for all of them
        out[key] = result.diagnostics
    for c in CASES.values():
        if len(c.stages) > 1:
            for t in c.targets:
                out[(c.name, t)] = compiler.compile(units_of(c.name, t)).diagnostics
    return out


@pytest.fixture(scope="module")
def mesa_results(gl_context) -> dict:
    mesa = MesaCompiler(gl_context)
    return {(c.name, t): mesa.compile(units_of(c.name, t)).diagnostics
            for c in CASES.values() for t in c.targets}


@pytest.fixture(scope="module")
def glslang_results(glslang_validator) -> dict:
    """glslangValidator exactly as ``check`` runs it."""
    return _run_glslang(GlslangCompiler(glslang_validator))


@pytest.fixture(scope="module")
def glslang_cascade_results(glslang_validator, tmp_path_factory) -> dict:
    """glslangValidator with -C: it goes on after a unit's first error."""
    wrapper = tmp_path_factory.mktemp("glslang") / "glslangValidator-C"
    wrapper.write_text(f'#!/bin/sh\nexec "{glslang_validator}" -C "$@"\n')
    wrapper.chmod(0o755)
    return _run_glslang(GlslangCompiler(str(wrapper)))


def results_for(request, backend: str) -> dict:
    return request.getfixturevalue("mesa_results" if backend == "mesa" else "glslang_cascade_results")


def located(case: Case, diags, severity: str = "error") -> list[tuple[str, int]]:
    return [(case.rel(d.path), d.line) for d in diags if d.severity == severity and d.path]


def unmapped(diags) -> list[Diagnostic]:
    """Errors left without a file (summaries dropped as ``check`` does)."""
    return [d for d in drop_summaries(list(diags)) if d.severity == "error" and d.path is None]


def _show(diags) -> str:
    return "\n" + format_text(list(diags))


# -- the corpus itself ----------------------------------------------------------------------------
def test_corpus_markers_agree_with_the_expectations():
    """Every "// ERROR: kind" marker (and #error line) is an expectation and the other way round."""
    for case in CASES.values():
        marked, notes = {}, set()
        for path in sorted(p for p in case.dir.rglob("*") if p.is_file()):
            file = path.relative_to(case.dir).as_posix()
            for n, text in enumerate(source_lines(case, file), 1):
                if m := _MARKER.search(text):
                    if m[1] == "NOTE":
                        notes.add((file, n))
                    else:
                        marked[(file, n)] = m[2]
                elif _ERROR_DIRECTIVE.match(text):
                    marked[(file, n)] = "directive"
        expected = {p.key: p.kind for p in case.errors}
        assert marked == expected, f"{case.name}: markers {marked} != cases.toml {expected}"
        assert notes == {(f, n) for f, n, _ in case.notes}, case.name
        for p in case.errors:
            assert p.kind in KINDS, p
            assert set(p.targets) <= set(case.targets) and set(p.backends) <= set(BACKENDS), p
            text = source_lines(case, p.file)[p.line - 1]
            if p.token:
                assert re.search(rf"(?<!\w){re.escape(p.token)}(?!\w)", text.split("//")[0]), p
                assert f"'{p.token}'" in text, f"{p}: the marker should name '{p.token}'"
            for site in p.via or ():
                file, _, line = site.rpartition(":")
                assert "#include" in source_lines(case, file)[int(line) - 1], (p, site)
        for stage_file in case.stages.values():
            assert (case.dir / stage_file).is_file(), (case.name, stage_file)


def test_corpus_size_and_coverage():
    assert len(PLANTED) >= 50
    both = [p for p in PLANTED if set(p.backends) == set(BACKENDS)]
    assert len(both) >= 50
    kinds = Counter(p.kind for p in PLANTED)
    assert all(kinds[k] >= 3 for k in KINDS), kinds
    covered = {s for c in CASES.values() for s in c.situations}
    assert REQUIRED_SITUATIONS <= covered, REQUIRED_SITUATIONS - covered
    versions = Counter(version_of(p.case, t) for p in PLANTED for t in p.targets)
    assert versions["330"] >= 10 and versions["300 es"] >= 10 and versions["150"] >= 5, versions
    # the situations say what they claim
    for case in CASES.values():
        texts = {p.relative_to(case.dir).as_posix(): p.read_bytes()
                 for p in case.dir.rglob("*") if p.is_file()}
        if "crlf" in case.situations:
            assert any(b"\r\n" in t for t in texts.values()), case.name
        if "continuation" in case.situations:
            assert any(b"\\\n" in t or b"\\\r\n" in t for t in texts.values()), case.name
        if "comment" in case.situations:
            assert any(re.search(rb"/\*[^\n]*\r?\n(.*\n)*?.*\*/", t) for t in texts.values()), case.name
        if "define" in case.situations:
            assert case.defines, case.name
        if "diamond" in case.situations:
            included = Counter(m for t in texts.values()
                               for m in re.findall(rb'#include\s+["<](?:\.\./\w+/)?([^">]+)', t))
            assert max(included.values()) >= 2, case.name
        if "es-path" in case.situations:
            assert any(b"GL_ES" in t for t in texts.values()), case.name


def test_crlf_files_are_really_crlf():
    """The files a case lists under crlf have CRLF line ends throughout, all others LF only."""
    spec = tomllib.loads((CORPUS / "cases.toml").read_text(encoding="utf-8"))["cases"]
    crlf = {CORPUS / name / f for name, c in spec.items() for f in c.get("crlf", [])}
    assert len(crlf) >= 8
    for path in sorted(p for p in CORPUS.rglob("*") if p.is_file() and p.name != "cases.toml"):
        data = path.read_bytes()
        if path in crlf:
            assert data.count(b"\r\n") == data.count(b"\n") > 0, f"{path} is not CRLF throughout"
        else:
            assert b"\r" not in data, f"{path} has a CR but is not listed under crlf"
    for name in ("crlf", "crlf_es", "version150_defines"):
        assert "\r" not in units_of(name, "own")["fragment"].text


# -- the real compilers ---------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("name", sorted(CASES))
def test_every_planted_error_maps_to_its_line(name, backend, request):
    """Mesa, and glslang with -C: mapped errors == planted errors (plus listed follow-ons)."""
    case = CASES[name]
    results = results_for(request, backend)
    for target in case.targets:
        diags = results[(name, target)]
        got = set(located(case, diags))
        expected = case.expected(target, backend)
        assert expected <= got, f"{target}: missing {sorted(expected - got)}{_show(diags)}"
        assert got <= expected | case.allowed(backend), \
            f"{target}: wrong places {sorted(got - expected - case.allowed(backend))}{_show(diags)}"
        assert not unmapped(diags), f"{target}: errors without a file{_show(unmapped(diags))}"
        for p in case.planted(target, backend):
            if p.via is not None:
                chains = {tuple(f"{case.rel(f)}:{n}" for f, n in d.included_from)
                          for d in diags if d.path and (case.rel(d.path), d.line) == p.key}
                assert chains == {p.via}, (str(p), chains)
        notes = set(located(case, diags, "note"))
        assert case.expected_notes(backend) <= notes, (target, notes)
        assert notes <= expected | case.expected_notes(backend), (target, notes)


@pytest.mark.parametrize("name", sorted(CASES))
def test_glslang_as_check_runs_it(name, glslang_results):
    """Without -C glslang stops at a unit's first error: that one still lands on its line."""
    case = CASES[name]
    for target in case.targets:
        diags = glslang_results[(name, target)]
        got = set(located(case, drop_summaries(list(diags))))
        expected = case.expected(target, "glslang")
        assert got <= expected | case.allowed("glslang"), f"{target}{_show(diags)}"
        assert bool(got & expected) == bool(expected), f"{target}{_show(diags)}"
        assert not unmapped(diags), f"{target}{_show(unmapped(diags))}"


def _column_params():
    out = []
    for p in PLANTED:
        if p.token is None:
            continue
        xfail = dict(p.column_xfail)
        for backend in p.backends:
            marks = [pytest.mark.xfail(strict=True, reason=xfail[backend])] if backend in xfail else []
            out.append(pytest.param(p, backend, id=f"{p.case}-{p.file}:{p.line}-{backend}", marks=marks))
    return out


@pytest.mark.parametrize(("planted", "backend"), _column_params())
def test_named_token_column(planted, backend, request):
    """An error that names a planted identifier points at the identifier's column."""
    case = CASES[planted.case]
    column = token_column(case, planted)
    results = results_for(request, backend)
    for target in planted.targets:
        diags = results[(planted.case, target)]
        hits = [d for d in diags if d.severity == "error" and d.path
                and (case.rel(d.path), d.line) == planted.key and message_token(d.message) == planted.token]
        assert hits, f"{target}: no error names {planted.token}{_show(diags)}"
        assert {d.column for d in hits} == {column}, f"{target}{_show(hits)}"


# -- every other vendor's log format --------------------------------------------------------------
_MESSAGES = {
    # vendor: (line template, message for kind with a token, message for each other kind)
    "nvidia": ("0({line}) : error {code}: {msg}", 'undefined variable "{tok}"', {
        "type": "implicit cast from \"float\" to \"vec2\"", "es": "implicit cast from \"int\" to \"float\"",
        "syntax": 'syntax error, unexpected \';\', expecting "::" at token ";"',
        "directive": "#error directive", "undeclared": "undefined function"}),
    "amd": ("ERROR: 0:{line}: {msg} ", "'{tok}' : undeclared identifier", {
        "type": "'=' :  cannot convert from 'float' to 'vec2'", "es": "'=' :  cannot convert from 'const int' to 'float'",
        "syntax": "'' : syntax error", "directive": "'#error' : stop", "undeclared": "'' : no matching function"}),
    "amd-legacy": ("ERROR: 0:{line}: error({code}) {msg}", "Undeclared identifier: {tok}", {
        "type": "Type mismatch", "es": "Implicit conversion not allowed", "syntax": 'Syntax error: ";" parse error',
        "directive": "#error stop", "undeclared": "No matching overloaded function"}),
    "intel": ("ERROR: 0:{line}: {msg}", "'{tok}' : undeclared identifier", {
        "type": "'=' : cannot convert", "es": "'>' : wrong operand types", "syntax": "'' : syntax error, unexpected SEMICOLON",
        "directive": "'#error' : stop", "undeclared": "'' : no matching overloaded function found"}),
    "apple": ("ERROR: 0:{line}: {msg}", "Use of undeclared identifier '{tok}'", {
        "type": "Incompatible types in initialization", "es": "Incompatible types in initialization",
        "syntax": "Expected ';'", "directive": "#error stop", "undeclared": "Invalid call"}),
    "angle": ("ERROR: 0:{line}: {msg}", "'{tok}' : undeclared identifier", {
        "type": "'=' : dimension mismatch", "es": "'>' : wrong operand types - no operation '>' exists",
        "syntax": "'' : syntax error", "directive": "'#error' : stop", "undeclared": "'' : no matching overloaded function found"}),
    "glslc": ("shader.frag:{line}: error: {msg}", "'{tok}' : undeclared identifier", {
        "type": "'=' :  cannot convert", "es": "'=' :  cannot convert from ' const int'", "syntax": "'' :  syntax error",
        "directive": "'#error' : stop", "undeclared": "'' : no matching overloaded function found"}),
}
_SUMMARY_LINES = {
    "nvidia": [], "amd": ["ERROR: 0:1: '' : compilation terminated ", "ERROR: 2 compilation errors.  No code generated."],
    "amd-legacy": ["ERROR: error(#273) 2 compilation errors.  No code generated"],
    "intel": ["ERROR: 2 compilation errors.  No code generated."], "apple": [],
    "angle": ["ERROR: 0:1: '' : compilation terminated", "ERROR: 2 compilation errors.  No code generated."],
    "glslc": ["2 errors generated."],
}


def vendor_line(vendor: str, planted: Planted, out_line: int) -> str:
    template, named, other = _MESSAGES[vendor]
    msg = named.format(tok=planted.token) if planted.token else other[planted.kind]
    return template.format(line=out_line, code="C1008" if vendor == "nvidia" else "#143", msg=msg)


def vendor_logs(cascade: dict):
    """(case, target, stage, [(planted, output line)]) per compiled unit, from glslang's own numbers."""
    for case in CASES.values():
        for target in case.targets:
            per_stage: dict[str, list] = {}
            for p in case.planted(target, "glslang"):
                if p.kind == "link":            # location-less in every vendor's log
                    continue
                hit = next((d for d in cascade[(case.name, target)] if d.severity == "error" and d.path
                            and (case.rel(d.path), d.line) == p.key), None)
                assert hit is not None, f"{p} [{target}]: glslang -C reports nothing there"
                per_stage.setdefault(hit.stage, []).append((p, hit.output_line))
            for stage, entries in per_stage.items():
                yield case, target, stage, entries


@pytest.mark.parametrize("vendor", sorted(_MESSAGES))
def test_vendor_logs_map_to_the_same_lines(vendor, glslang_cascade_results):
    """A log in the vendor's format, for the flattened text, maps each entry to the planted line."""
    count = 0
    for case, target, stage, entries in vendor_logs(glslang_cascade_results):
        unit = units_of(case.name, target)[stage]
        log = "\n".join([vendor_line(vendor, p, n) for p, n in entries] + _SUMMARY_LINES[vendor]) + "\n"
        diags = drop_summaries(remap(parse_log(log), unit))
        got = sorted(located(case, diags))
        assert got == sorted(p.key for p, _ in entries), f"{case.name} {target}:\n{log}{_show(diags)}"
        lost = [d for d in diags if d.output_line is not None and d.path is None]
        assert not lost, f"{case.name} {target}:\n{log}{_show(lost)}"   # summaries have no line
        for (p, _), d in zip(entries, [d for d in diags if d.path]):
            if p.token:                           # no column in the log: the token's place is used
                assert d.column == token_column(case, p), (vendor, str(p), d.column)
        count += len(entries)
    assert count >= 50


def test_acceptance_summary(mesa_results, glslang_results, glslang_cascade_results, capsys):
    """100 % of the planted errors map, per backend and vendor format; prints the counts."""
    mapped = Counter()
    total = Counter()
    for p in PLANTED:
        case = CASES[p.case]
        for target in p.targets:
            for backend, results in (("mesa", mesa_results), ("glslang", glslang_cascade_results)):
                if backend in p.backends:
                    total[backend] += 1
                    mapped[backend] += p.key in set(located(case, results[(p.case, target)]))
    firsts = sum(bool(set(located(CASES[n], drop_summaries(list(d))))) for (n, _), d in glslang_results.items())
    vendor_entries = sum(len(e) for *_, e in vendor_logs(glslang_cascade_results))
    assert mapped == total
    kinds = Counter(p.kind for p in PLANTED)
    situations = Counter(s for c in CASES.values() for s in c.situations for _ in c.errors)
    versions = Counter(version_of(p.case, t) for p in PLANTED for t in p.targets)
    with capsys.disabled():
        print(f"\nplanted-error corpus: {len(PLANTED)} planted errors in {len(CASES)} cases "
              f"({sum(set(p.backends) == set(BACKENDS) for p in PLANTED)} seen by both backends)")
        print("  kinds: " + ", ".join(f"{k} {kinds[k]}" for k in KINDS))
        print("  (error, target) pairs by #version: " + ", ".join(f"{v} {n}" for v, n in sorted(versions.items())))
        print("  errors per situation: " + ", ".join(f"{s} {n}" for s, n in sorted(situations.items())))
        for backend in BACKENDS:
            print(f"  {backend}: {mapped[backend]}/{total[backend]} (error, target) pairs on the exact file and line")
        print(f"  glslang as check runs it (first error per unit): {firsts} units, each on a planted line")
        print(f"  vendor formats: {len(_MESSAGES)} x {vendor_entries} log entries on the exact file and line")
