"""Shared fixtures: real backends, skipped where missing locally, required under CI=true."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest


def unavailable(reason: str):
    """Skip on a developer machine; under CI (which has Mesa and glslang) fail instead."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (required when CI=true)", pytrace=False)
    pytest.skip(reason)


# markers (pyproject.toml) given by the fixtures a test uses, directly or through others
FIXTURE_MARKERS = {
    "gl": {"gl_context"},
    "data": {"austria_dem_path", "alpine_tiles"},
    "browser": {"browser"},
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        for marker, fixtures in FIXTURE_MARKERS.items():
            if used & fixtures:
                item.add_marker(marker)
        callspec = getattr(item, "callspec", None)  # the compiler chosen by request.getfixturevalue
        if callspec is not None and callspec.params.get("backend") == "mesa":
            item.add_marker("gl")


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


# -- the real terrain data (../shared/data beside the project; never committed) ------------------
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
AUSTRIA_DEM = SHARED_DATA / "austria_dem_wgs84.tif"
ALPINE_TILES = SHARED_DATA / "alpine_tiles"


def need_data(path: Path) -> Path:
    if not path.exists():
        unavailable(f"real terrain data not available: {path} is absent (../shared/data)")
    return path


@pytest.fixture(scope="session")
def austria_dem_path() -> Path:   # the name marks the tests `data`
    return need_data(AUSTRIA_DEM)


@pytest.fixture(scope="session")
def alpine_tiles() -> Path:
    return need_data(ALPINE_TILES)
