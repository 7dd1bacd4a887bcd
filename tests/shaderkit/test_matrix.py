"""The full matrix from residual texts (shaderkit.residual, shaderkit.matrix) against its
definitions: every key resolved by the variant tree, and glslangValidator -E as the oracle."""

from __future__ import annotations

import random
import shutil
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st

from shaderkit.errors import ManifestError, PreprocessError
from shaderkit.matrix import Matrix, analyse_matrix, matrix_keys
from shaderkit.matrix_bundle import variant_text
from shaderkit.programs import load_manifest
from shaderkit.variants import VariantResolver
from tests.shaderkit.test_variants import _report_by_keys, projects

SUFFIX = {"vertex": ".vert", "fragment": ".frag"}


@st.composite
def constrained_projects(draw) -> dict:
    """``test_variants.projects`` plus, at random, a constraint (``when``), a toggle and a set."""
    files = draw(projects())
    text = files["programs.toml"]
    axes = tomllib.loads(text)["axes"]
    names = sorted(axes)
    multi = [a for a in names if len(axes[a]["values"]) > 1]
    if multi and draw(st.booleans()):
        x = draw(st.sampled_from(multi))
        y = draw(st.sampled_from([a for a in names if a != x]))
        allowed = draw(st.lists(st.sampled_from(axes[y]["values"]), min_size=1, unique=True))
        line = f"[axes.{x}]\nvalues = {axes[x]['values']}"
        text = text.replace(line, f"{line}\nwhen = {{ {y} = {sorted(allowed)} }}")
    toggle = draw(st.sampled_from(names + [None]))
    if toggle is not None:
        text += f'[toggles]\n{toggle} = "all"\n'
    for k in range(draw(st.integers(0, 2))):
        axis = draw(st.sampled_from([a for a in names if a != toggle]))
        text += f"[sets.g{k}.s]\naxes = {{ {axis} = {draw(st.sampled_from(axes[axis]['values']))} }}\n"
    return {**files, "programs.toml": text}


def _load(tmp: str, files: dict):
    for name, text in files.items():
        Path(tmp, name).write_text(text)
    try:
        return load_manifest(Path(tmp, "programs.toml"))
    except ManifestError:   # a set the constraint rules out, a toggle a set fixes
        reject()


@pytest.mark.slow
@settings(max_examples=80, deadline=None, derandomize=True)
@given(constrained_projects())
def test_matrix_report_equals_the_report_by_keys(files):
    with tempfile.TemporaryDirectory() as tmp:
        manifest = _load(tmp, files)
        matrix = Matrix(VariantResolver(manifest))     # shared by both programs, as in `variants`
        for program in manifest.programs.values():
            ref = VariantResolver(manifest)
            expected = _report_by_keys(ref, program, manifest.targets)
            got = analyse_matrix(matrix, program).as_json()
            reach = ref.reachable_keys(program)
            reached = {t: {ref.resolve(k, t).program_hash for k in reach} for t in manifest.targets}
            assert got.pop("reachable") == len(reach) * len(manifest.targets)
            assert got.pop("reachable_unique") == sum(map(len, reached.values()))
            for t, figures in got["per_target"].items():
                assert figures.pop("reachable") == len(reach)
                assert figures.pop("reachable_unique") == len(reached[t])
            assert got == expected, files
            # not only the counts: every key's program hash is the resolver's
            keys = matrix_keys(ref, program)
            for target in manifest.targets:
                assert matrix.program_hashes(program, target, keys) == [
                    ref.resolve(ref.key(program, v), target).program_hash for v in keys]
        assert matrix.fallbacks == 0   # these sources need no key-by-key resolution


def _oracle(text: str, stage: str) -> tuple[int, list[str]]:
    from shaderkit.oracle import glslang_preprocess_text, token_stream

    rc, out = glslang_preprocess_text(text, SUFFIX[stage])
    return rc, token_stream(out) if rc == 0 else []


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("glslangValidator") is None, reason="glslangValidator not installed")
@settings(max_examples=20, deadline=None, derandomize=True)
@given(constrained_projects(), st.randoms(use_true_random=False))
def test_shared_programs_are_token_identical_for_the_oracle(files, rnd: random.Random):
    """Variants with one program hash compile the same tokens: glslang -E of each one's text
    as a matrix bundle client builds it (the residual with its defines); and that is the token
    stream of the text the resolver flattens for it."""
    with tempfile.TemporaryDirectory() as tmp:
        manifest = _load(tmp, files)
        resolver = VariantResolver(manifest)
        matrix = Matrix(resolver)
        for program in manifest.programs.values():
            keys = matrix_keys(resolver, program)
            for target in manifest.targets:
                groups: dict[str, list] = {}
                for values, h in zip(keys, matrix.program_hashes(program, target, keys)):
                    groups.setdefault(h, []).append(values)
                shared = [g for g in groups.values() if len(g) > 1]
                picked = rnd.sample(shared, min(3, len(shared))) + rnd.sample(
                    list(groups.values()), min(2, len(groups)))
                for group in picked:
                    members = rnd.sample(group, min(3, len(group)))
                    for stage in sorted(program.stages):
                        part = matrix.stage(program, stage, target)
                        streams = [_oracle(variant_text(part.unit.text, part.unit.define_lines, v), stage)
                                   for v in members]
                        assert all(s == streams[0] for s in streams), (program.name, target, members)
                        leaf = resolver.resolve(resolver.key(program, members[0]), target).units[stage]
                        assert _oracle(leaf.text, stage) == streams[0]


# -- stages the residual cannot decide by itself: resolved key by key --------------------------
FALLBACK_MANIFEST = """\
targets = ["gl330", "es300"]
[axes.MODE]
values = [0, 1, 2]
[programs.p]
fragment = "p.frag"
axes = ["MODE"]
"""


def test_an_undecidable_condition_falls_back_to_the_resolver(tmp_path):
    # an extension macro is the driver's to know: the residual keeps its #if, its keys go one by one
    (tmp_path / "p.frag").write_text("#if defined(GL_EXT_frag_depth) && MODE == 1\nfloat x;\n#endif\n"
                                     "#if MODE == 2\nfloat y;\n#endif\nvoid main() {}\n")
    (tmp_path / "programs.toml").write_text(FALLBACK_MANIFEST)
    manifest = load_manifest(tmp_path / "programs.toml")
    resolver = VariantResolver(manifest)
    matrix = Matrix(resolver)
    program = manifest.programs["p"]
    report = analyse_matrix(matrix, program).as_json()
    assert matrix.stage(program, "fragment", "gl330").residual is None and matrix.fallbacks > 0
    expected = _report_by_keys(VariantResolver(manifest), program, manifest.targets)
    assert {k: v for k, v in report.items() if k in expected and k != "per_target"} == {
        k: v for k, v in expected.items() if k != "per_target"}


def test_an_error_the_undecided_branches_raise_is_the_resolvers_too(tmp_path):
    # GLSL ES: SHADOWS is undefined; with MODE unknown it is evaluated and fails -- in the
    # residual as in the variant tree's first scan, so both refuse every key at es300
    (tmp_path / "p.frag").write_text("#if MODE == 1 && SHADOWS\nfloat x;\n#endif\nvoid main() {}\n")
    (tmp_path / "programs.toml").write_text(FALLBACK_MANIFEST)
    manifest = load_manifest(tmp_path / "programs.toml")
    resolver = VariantResolver(manifest)
    matrix = Matrix(resolver)
    program = manifest.programs["p"]
    keys = matrix_keys(resolver, program)
    assert matrix.program_hashes(program, "gl330", keys) == [
        resolver.resolve(resolver.key(program, v), "gl330").program_hash for v in keys]
    assert matrix.stage(program, "fragment", "es300").unit is None
    for values in keys:
        with pytest.raises(PreprocessError, match="SHADOWS"):
            resolver.resolve(resolver.key(program, values), "es300")
        with pytest.raises(PreprocessError, match="SHADOWS"):
            matrix.program_hashes(program, "es300", [values])
