"""Tile folder, HTTP tile server (a real local aiohttp server) and combined sources."""

from __future__ import annotations

import asyncio
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from aiohttp import web

from shaderkit.errors import SourceReadError, UsageError
from shaderkit.renderer.errors import TileFormatError, TileServerError
from shaderkit.renderer.terrain.geo import TileId, tile_for_lonlat
from shaderkit.renderer.terrain.tilesource import (
    ORTHO_PATTERN,
    CombinedTileSource,
    FolderTileSource,
    HttpTileSource,
    fetch_all,
    format_pattern,
    open_source,
    write_tile_folder,
)
from tests.conftest import unavailable

SHARED_DATA = Path(__file__).resolve().parents[3] / "shared" / "data"  # ../shared/data from the project root
AUSTRIA_DEM = SHARED_DATA / "austria_dem_wgs84.tif"
ALPINE_TILES = SHARED_DATA / "alpine_tiles"

# children of TMS 6/34/41; their ortho photos are in alpine_tiles/quad/{z}_{x}_{y}.jpg
QUAD = [TileId(7, 68, 82), TileId(7, 68, 83), TileId(7, 69, 82), TileId(7, 69, 83)]
HEIGHTS_PATH = "/tiles/alpine_png/{z}/{x}/{y}.png"
ORTHO_PATH = "/raw/basemap/tiles/{z}/{y_xyz}/{x}.jpeg"


def test_patterns():
    t = TileId(7, 68, 83)
    assert format_pattern("{z}/{x}/{y}.png", t) == "7/68/83.png"
    assert format_pattern(ORTHO_PATH, t) == "/raw/basemap/tiles/7/44/68.jpeg"
    with pytest.raises(UsageError, match="pattern"):
        format_pattern("{zoom}/{x}", t)


@dataclass
class Served:
    root: Path
    tiles: list
    source: object  # the DEM tile source the folder was made from
    with_ortho: bool


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Served:
    """A tile folder made from the Austria DEM with the real ortho photos of the quad; without
    ../shared/data, from the embedded Jacksboro DEM (heights only), so the HTTP tests still run."""
    from shaderkit.renderer.errors import EmbeddedDemUnavailableError
    from shaderkit.renderer.terrain.dem import load_jacksboro, read_geotiff
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    root = tmp_path_factory.mktemp("tiles")
    if AUSTRIA_DEM.exists() and ALPINE_TILES.exists():
        source, tiles = DemTileSource(read_geotiff(AUSTRIA_DEM)), QUAD
    else:
        try:
            source = DemTileSource(load_jacksboro())
        except EmbeddedDemUnavailableError as err:
            unavailable(f"neither ../shared/data nor the embedded DEM: {err}")
        t = tile_for_lonlat(-84.25, 36.59, 12)
        tiles = [t, TileId(t.z, t.x + 1, t.y), TileId(t.z, t.x, t.y + 1), TileId(t.z, t.x + 1, t.y + 1)]
    assert write_tile_folder(source, tiles, root) == tiles
    with_ortho = tiles == QUAD
    if with_ortho:
        for t in QUAD:
            shutil.copy(ALPINE_TILES / "quad" / f"{t.z}_{t.x}_{t.y}.jpg", root / format_pattern(ORTHO_PATTERN, t))
    return Served(root, tiles, source, with_ortho)


@pytest.fixture(scope="module")
def tile_folder(austria_source, alpine_tiles, served) -> Path:
    """The Austria folder (skips without ../shared/data)."""
    assert served.with_ortho
    return served.root


def test_folder_source(served):
    source = FolderTileSource(served.root)
    for t in served.tiles:
        data = source.fetch(t)
        np.testing.assert_array_equal(data.height_rgb, served.source.fetch(t).height_rgb)
        assert data.ortho is None if not served.with_ortho else data.ortho.shape == (256, 256, 3)
    assert source.fetch(TileId(7, 0, 0)).empty  # missing file = empty tile
    assert source.fetch(TileId(7, 0, 0)).ortho is None


def test_folder_source_errors(tmp_path):
    with pytest.raises(SourceReadError, match="not found"):
        FolderTileSource(tmp_path / "absent")
    (tmp_path / "3" / "1").mkdir(parents=True)
    (tmp_path / "3" / "1" / "2.png").write_bytes(b"garbage")
    with pytest.raises(TileFormatError, match="3/1/2.png"):
        FolderTileSource(tmp_path).fetch(TileId(3, 1, 2))


def test_quad_ortho_folder_and_combined_source(alpine_tiles, austria_source):
    ortho = FolderTileSource(alpine_tiles / "quad", heights=None, ortho="{z}_{x}_{y}.jpg")
    combined = CombinedTileSource(austria_source, ortho)
    data = combined.fetch(QUAD[3])
    assert data.ortho.shape == (256, 256, 3) and not data.empty
    assert combined.fetch(TileId(9, 274, 332)).ortho is None  # heights there, no photo
    assert combined.height_range(QUAD[3]) == austria_source.height_range(QUAD[3])
    tiles = fetch_all(combined, QUAD, workers=4)
    assert list(tiles) == QUAD and all(tiles[t].ortho is not None for t in QUAD)


def test_open_source(austria_dem_path, tile_folder):
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    assert isinstance(open_source(austria_dem_path), DemTileSource)
    assert isinstance(open_source(tile_folder), FolderTileSource)
    assert isinstance(open_source("http://127.0.0.1:1/{z}/{x}/{y}.png"), HttpTileSource)
    with pytest.raises(UsageError):
        HttpTileSource("ftp://example/{z}/{x}/{y}.png")
    with pytest.raises(UsageError):
        HttpTileSource(timeout=0)


# ---- a real HTTP server on 127.0.0.1 ---------------------------------------------------------

def tile_app(folder, requests: list) -> web.Application:
    """Serves the folder with the original's URL patterns, plus a slow and a broken route."""
    app = web.Application()

    async def heights(request):
        requests.append(request.path)
        path = folder / request.match_info["z"] / request.match_info["x"] / f"{request.match_info['y']}.png"
        return web.FileResponse(path) if path.is_file() else web.Response(status=404)

    async def ortho(request):
        requests.append(request.path)
        z, y_xyz = int(request.match_info["z"]), int(request.match_info["y"])
        path = folder / str(z) / request.match_info["x"] / f"{(1 << z) - 1 - y_xyz}.jpeg"
        return web.FileResponse(path) if path.is_file() else web.Response(status=404)

    async def slow(request):
        await asyncio.sleep(1.0)
        return web.Response(status=404)

    async def broken(request):
        return web.Response(status=500, text="boom")

    app.router.add_get("/tiles/alpine_png/{z}/{x}/{y}.png", heights)
    app.router.add_get("/raw/basemap/tiles/{z}/{y}/{x}.jpeg", ortho)
    app.router.add_get("/slow/{z}/{x}/{y}.png", slow)
    app.router.add_get("/broken/{z}/{x}/{y}.png", broken)
    return app


@pytest.mark.asyncio
async def test_http_source_against_a_local_server(aiohttp_server, served, tmp_path):
    requests: list[str] = []
    server = await aiohttp_server(tile_app(served.root, requests), host="127.0.0.1", port=0)
    base = f"http://127.0.0.1:{server.port}"
    source = HttpTileSource(base + HEIGHTS_PATH, base + ORTHO_PATH, cache_dir=tmp_path / "cache", timeout=2.0)
    tile = served.tiles[1]

    data = await asyncio.to_thread(source.fetch, tile)
    np.testing.assert_array_equal(data.height_rgb, served.source.fetch(tile).height_rgb)
    assert (data.ortho is not None) == served.with_ortho
    if served.with_ortho:
        assert data.ortho.shape == (256, 256, 3)
    assert requests == [format_pattern(HEIGHTS_PATH, tile), format_pattern(ORTHO_PATH, tile)]

    # the disk cache answers the second time: no request reaches the server
    again = await asyncio.to_thread(source.fetch, tile)
    np.testing.assert_array_equal(again.height_rgb, data.height_rgb)
    assert len(requests) == 2 and source.requests == 2
    assert (tmp_path / "cache" / "heights" / format_pattern("{z}/{x}/{y}.png", tile)).is_file()

    # 404 = empty tile, remembered in the cache
    missing = await asyncio.to_thread(source.fetch, TileId(7, 10, 10))
    assert missing.empty and missing.ortho is None
    await asyncio.to_thread(source.fetch, TileId(7, 10, 10))
    assert len(requests) == 4

    # several tiles in parallel threads
    tiles = await asyncio.to_thread(fetch_all, source, served.tiles, 4)
    assert all(not tiles[t].empty for t in served.tiles)


@pytest.mark.asyncio
async def test_http_source_failures(aiohttp_server, served):
    server = await aiohttp_server(tile_app(served.root, []), host="127.0.0.1", port=0)
    base = f"http://127.0.0.1:{server.port}"
    tile = served.tiles[0]

    slow = HttpTileSource(base + "/slow/{z}/{x}/{y}.png", None, timeout=0.2)
    with pytest.raises(TileServerError, match="timed out after 0.2 s") as info:
        await asyncio.to_thread(slow.fetch, tile)
    assert isinstance(info.value, ConnectionError)

    broken = HttpTileSource(base + "/broken/{z}/{x}/{y}.png", None, timeout=2.0)
    with pytest.raises(TileServerError, match="HTTP 500") as info:
        await asyncio.to_thread(broken.fetch, tile)
    assert info.value.status == 500

    # the server goes down: a clear error naming the URL, not an empty tile
    source = HttpTileSource(base + HEIGHTS_PATH, None, timeout=2.0)
    await server.close()
    with pytest.raises(TileServerError, match="unreachable") as info:
        await asyncio.to_thread(source.fetch, tile)
    assert info.value.url.startswith(base)
