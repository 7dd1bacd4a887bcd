"""Fixtures for the renderer's data-layer tests: the shared real data and the embedded DEM.

``../shared/data`` (relative to the project root) and the embedded DEM (shipped with matplotlib)
are optional locally: tests that need one skip with the reason when it is absent; under CI=true
they fail instead (``unavailable``).  Tests using the data fixtures are marked ``data``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import ALPINE_TILES, AUSTRIA_DEM, SHARED_DATA, unavailable  # noqa: F401  (data fixtures: tests/conftest.py)

PROJECT_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def austria_dem(austria_dem_path):
    from shaderkit.renderer.terrain.dem import read_geotiff

    return read_geotiff(austria_dem_path)


@pytest.fixture(scope="session")
def austria_source(austria_dem):
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    return DemTileSource(austria_dem)


@pytest.fixture(scope="session")
def jacksboro():
    from shaderkit.renderer.errors import EmbeddedDemUnavailableError
    from shaderkit.renderer.terrain.dem import load_jacksboro

    try:
        return load_jacksboro()
    except EmbeddedDemUnavailableError as err:
        unavailable(str(err))
