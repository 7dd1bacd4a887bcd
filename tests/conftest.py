"""Shared fixtures: real backends, skipped where missing locally, required under CI=true."""

from __future__ import annotations

import os
import shutil

import pytest


def unavailable(reason: str):
    """Skip on a developer machine; under CI (which has Mesa and glslang) fail instead."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (required when CI=true)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def gl_context():
    from shaderkit.errors import CompilerUnavailableError
    from shaderkit.gl import create_context

    try:
        ctx = create_context()
    except CompilerUnavailableError as err:
        unavailable(str(err))
    yield ctx
    ctx.release()


@pytest.fixture(scope="session")
def glslang_validator() -> str:
    path = shutil.which("glslangValidator")
    if path is None:
        unavailable("glslangValidator not found (apt-get install glslang-tools)")
    return path
