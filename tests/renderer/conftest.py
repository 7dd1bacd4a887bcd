"""Fixtures for the renderer's data-layer tests: the shared real data and the embedded DEM.

``../shared/data`` (relative to the project root) and the embedded DEM (shipped with matplotlib)
are optional locally: tests that need one skip with the reason when it is absent; under CI=true
they fail instead (``unavailable``).  Tests using the data fixtures are marked ``data``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import unavailable

PROJECT_ROOT = Path(__file__).resolve().parents[2]
SHARED_DATA = PROJECT_ROOT.parent / "shared" / "data"
AUSTRIA_DEM = SHARED_DATA / "austria_dem_wgs84.tif"
ALPINE_TILES = SHARED_DATA / "alpine_tiles"


def _need(path: Path) -> Path:
    if not path.exists():
        unavailable(f"real terrain data not available: {path} is absent (../shared/data)")
    return path


@pytest.fixture(scope="session")
def austria_dem_path() -> Path:
    return _need(AUSTRIA_DEM)


@pytest.fixture(scope="session")
def alpine_tiles() -> Path:
    return _need(ALPINE_TILES)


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
