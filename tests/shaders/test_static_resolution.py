"""Static resolution is sound: for random variants of the project's programs, glslang -E of our
resolved text has the token stream of glslang -E of the unresolved sources with the same -D's.

glslang needs ``#extension GL_GOOGLE_include_directive`` to include and does not implement
``#pragma once``, so the oracle reads a copy of shaders/ where each ``#pragma once`` file is
wrapped in an include guard, and whose stage files get ``#version`` and that extension line.
"""

from __future__ import annotations

import random
import re
import shutil
from pathlib import Path

import pytest

from shaderkit.oracle import glslang_preprocess, glslang_preprocess_text, token_stream
from shaderkit.programs import load_manifest
from shaderkit.variants import VariantResolver

ROOT = Path(__file__).resolve().parents[2] / "shaders"
VERSION = {"gl330": "#version 330", "es300": "#version 300 es"}


@pytest.fixture(scope="module")
def oracle_tree(tmp_path_factory, glslang_validator):
    out = tmp_path_factory.mktemp("oracle-shaders")
    for path in ROOT.rglob("*"):
        if path.is_dir():
            continue
        dest = out / path.relative_to(ROOT)
        dest.parent.mkdir(parents=True, exist_ok=True)
        text = path.read_text()
        if re.search(r"^\s*#\s*pragma\s+once\s*$", text, re.M):
            guard = "ORACLE_ONCE_" + re.sub(r"\W", "_", str(path.relative_to(ROOT))).upper()
            text = re.sub(r"^\s*#\s*pragma\s+once\s*$", "", text, flags=re.M)
            text = f"#ifndef {guard}\n#define {guard}\n{text}\n#endif\n"
        dest.write_text(text)
    return out


def _sample_keys(resolver, program, rng, n=3):
    keys = resolver.all_keys(program)
    return rng.sample(keys, min(n, len(keys)))


@pytest.mark.slow
@pytest.mark.parametrize("target", ["gl330", "es300"])
def test_resolved_text_matches_the_oracle_on_random_variants(oracle_tree, target):
    manifest = load_manifest(ROOT / "programs.toml")
    resolver = VariantResolver(manifest)
    rng = random.Random(20261214)
    compared = 0
    for name, program in sorted(manifest.programs.items()):
        for key in _sample_keys(resolver, program, rng):
            build = resolver.resolve(key, target)
            defines = {k: str(v) for k, v in key.values}
            for stage, unit in build.units.items():
                rel = program.stages[stage]
                wrapped = oracle_tree / ("oracle_" + rel.replace("/", "_"))
                wrapped.write_text(f"{VERSION[target]}\n#extension GL_GOOGLE_include_directive : require\n"
                                   f'#include "{rel}"\n')
                rc, expected = glslang_preprocess(str(wrapped), defines=defines, include_dirs=[oracle_tree])
                assert rc == 0, expected
                rc2, ours = glslang_preprocess_text(unit.text, "." + {"vertex": "vert", "fragment": "frag"}[stage])
                assert rc2 == 0, ours
                assert token_stream(ours) == token_stream(expected), f"{key} {stage} {target}"
                compared += 1
    assert compared >= 2 * len(manifest.programs)
