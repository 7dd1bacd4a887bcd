"""Terrain tiles from the server (serve --dem / --tiles / --ortho): bytes, ETags, 404s, bounds."""

from __future__ import annotations

import asyncio
import hashlib
import http.client
import shutil
import subprocess
import sys
import threading
import urllib.parse
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shaderkit.server import ServerConfig, ServerConfigError, create_app, keys, start_server

IMMUTABLE = "public, max-age=31536000, immutable"
# children of TMS 6/34/41 (Austria); their photos are alpine_tiles/quad/{z}_{x}_{y}.jpg
QUAD = [(7, 68, 82), (7, 68, 83), (7, 69, 82), (7, 69, 83)]


# -- data (austria_dem_path, alpine_tiles: tests/conftest.py) ---------------------------------
@pytest.fixture(scope="module")
def dem_npz(tmp_path_factory) -> Path:
    """A small synthetic lon/lat DEM (10..13 E, 46..48 N) with a nodata hole, as an NPZ."""
    rows, cols = 160, 240
    lat = np.linspace(48, 46, rows)[:, None]
    lon = np.linspace(10, 13, cols)[None, :]
    h = (1200 + 800 * np.sin(lon * 3.1) * np.cos(lat * 2.3) + 40 * lon).astype(np.float32)
    h[20:40, 30:60] = -9999.0
    path = tmp_path_factory.mktemp("dem") / "synthetic.npz"
    np.savez(path, elevation=h, xmin=10.0, xmax=13.0, ymin=46.0, ymax=48.0, crs="EPSG:4326", nodata=-9999.0)
    return path


@pytest.fixture(scope="module")
def reference(dem_npz):
    """The renderer's own tiles of the synthetic DEM: what the server must serve."""
    from shaderkit.renderer.terrain.dem import read_npz
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    return DemTileSource(read_npz(dem_npz))


def _tile_in(lon: float, lat: float, z: int):
    from shaderkit.renderer.terrain.geo import tile_for_lonlat

    return tile_for_lonlat(lon, lat, z)


def _png_of(source, tile) -> bytes:
    from shaderkit.renderer.terrain.heights import with_nodata_flag, write_height_png

    data = source.fetch(tile)
    assert not data.empty
    return write_height_png(with_nodata_flag(data.height_rgb, data.valid))  # B = 255 over no data


def _url(tile, ext="png", layer="tiles") -> str:
    return f"/{layer}/{tile[0]}/{tile[1]}/{tile[2]}.{ext}"


@pytest_asyncio.fixture
async def dem_client(aiohttp_client, project, dem_npz):
    async def make(**overrides):
        config = ServerConfig(root=str(project), port=0, watch=False, dem=str(dem_npz), **overrides)
        return await aiohttp_client(create_app(config))
    return make


# -- a DEM: generated tiles ------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_dem_tile_is_the_renderers_tile(dem_client, reference):
    from shaderkit.renderer.terrain.heights import decode_heights, read_height_png

    client = await dem_client()
    for z in (5, 8, 10):
        tile = _tile_in(11.5, 47.0, z)
        resp = await client.get(_url(tile))
        assert resp.status == 200, await resp.text()
        body = await resp.read()
        assert resp.content_type == "image/png"
        assert body == _png_of(reference, tile)            # byte-identical to write_height_png
        rgb = read_height_png(body)
        assert rgb.shape == (65, 65, 3)
        np.testing.assert_array_equal(decode_heights(rgb), reference.fetch(tile).heights_m())
        assert resp.headers["ETag"] == f'"{hashlib.sha256(body).hexdigest()}"'
        assert resp.headers["Cache-Control"] == IMMUTABLE
        assert "Origin" in resp.headers.get("Vary", "")
        assert resp.headers["X-Content-Type-Options"] == "nosniff"


@pytest.mark.asyncio
async def test_dem_tile_flags_no_data_in_blue(dem_client, reference):
    """B = 255 exactly where the DEM source's ``valid`` is False (the DEM's east edge, the nodata
    hole), 0 elsewhere; R and G the original's heights; an all-valid tile keeps B = 0."""
    from shaderkit.renderer.terrain.heights import NODATA_B, decode_heights, read_height_png

    client = await dem_client()
    for lon, lat, z in ((13.0, 47.0, 9), (10.55, 47.6, 10)):      # the east edge; the hole
        tile = _tile_in(lon, lat, z)
        want = reference.fetch(tile)
        assert want.valid is not None and want.valid.any() and not want.valid.all(), tile
        resp = await client.get(_url(tile))
        assert resp.status == 200
        rgb = read_height_png(await resp.read())
        np.testing.assert_array_equal(rgb[..., 2] == NODATA_B, ~want.valid)
        assert set(np.unique(rgb[..., 2])) == {0, NODATA_B}
        np.testing.assert_array_equal(decode_heights(rgb), want.heights_m())
    inner = _tile_in(12.0, 47.0, 10)
    assert reference.fetch(inner).valid is None
    rgb = read_height_png(await (await client.get(_url(inner))).read())
    assert not rgb[..., 2].any()


@pytest.mark.asyncio
async def test_etag_304_and_head(dem_client):
    client = await dem_client()
    url = _url(_tile_in(11.5, 47.0, 9))
    first = await client.get(url)
    body, etag = await first.read(), first.headers["ETag"]
    for header in (etag, f"W/{etag}", f'"nope", {etag}', "*"):
        resp = await client.get(url, headers={"If-None-Match": header})
        assert resp.status == 304, header
        assert resp.headers["ETag"] == etag and resp.headers["Cache-Control"] == IMMUTABLE
        assert await resp.read() == b""
    resp = await client.get(url, headers={"If-None-Match": '"other"'})
    assert resp.status == 200 and await resp.read() == body
    head = await client.head(url)
    assert head.status == 200 and head.headers["ETag"] == etag
    assert int(head.headers["Content-Length"]) == len(body)
    assert await head.read() == b""
    assert (await client.head(url, headers={"If-None-Match": etag})).status == 304
    assert (await client.head("/tiles/3/9/9.png")).status == 404


NOT_TILES = [
    "/tiles/9/0/0.png",            # outside the data (the south-west corner of the world)
    "/tiles/9/511/511.png",
    "/tiles/31/0/0.png", "/tiles/30/0/0.png", "/tiles/19/1/1.png",   # beyond the zoom range
    "/tiles/3/8/0.png", "/tiles/3/0/8.png",                           # beyond the grid
    "/tiles/-1/0/0.png", "/tiles/3/-1/0.png", "/tiles/3/1/-1.png",
    "/tiles/3/1/1.5.png", "/tiles/3/01/1.png", "/tiles/03/1/1.png", "/tiles/3/+1/1.png",
    "/tiles/99999999999999999999999999/1/1.png", "/tiles/8/" + "9" * 400 + "/1.png",
    "/tiles/3/1/1.jpeg", "/tiles/3/1/1.PNG", "/tiles/3/1/1", "/tiles/3/1.png", "/tiles/3/1/1/1.png",
    "/tiles/", "/tiles/a/b/c.png", "/tiles/z/x/y.png", "/tiles/%D9%A3/1/1.png",   # Arabic-Indic 3
    "/tiles/3/1/1.png%00", "/tiles/3/1/%2e%2e.png", "/tiles/3/1/1.png.png", "/tiles/ 3/1/1.png",
    "/ortho/7/68/83.jpeg",         # no ortho source with a bare --dem
]


@pytest.mark.asyncio
async def test_not_tiles_are_404(dem_client):
    client = await dem_client()
    for path in NOT_TILES:
        resp = await client.get(path)
        assert resp.status == 404, (path, resp.status, await resp.text())
        assert resp.content_type == "application/json"
        assert (await resp.json())["status"] == 404
    assert client.app[keys.tiles].generated == 0     # refused before any work
    assert (await client.get(_url(_tile_in(11.5, 47.0, 5)))).status == 200


@pytest.mark.asyncio
async def test_a_tile_without_data_is_404_and_remembered(dem_client, reference):
    from shaderkit.renderer.terrain.geo import tile_bounds

    client = await dem_client()
    # a tile inside the coverage rectangle but on nodata only (the hole at rows 20..40, cols 30..60)
    tile = _tile_in(10.0 + 45 * 3 / 240, 48.0 - 30 * 2 / 160, 11)
    assert tile_bounds(tile).intersects(reference.coverage) and reference.fetch(tile).empty
    for _ in range(3):
        assert (await client.get(_url(tile))).status == 404
    assert client.app[keys.tiles].generated == 1


@pytest.mark.asyncio
async def test_no_tile_source_no_tile_routes(client):
    resp = await client.get("/tiles/3/1/1.png")
    assert resp.status == 404
    assert keys.tiles not in client.app


@pytest.mark.asyncio
async def test_twenty_concurrent_tiles_within_the_cap(dem_client, reference):
    client = await dem_client()
    service = client.app[keys.tiles]
    lock, running, peak = threading.Lock(), [0], [0]
    fetch = service.source.fetch

    def counted(tile):
        with lock:
            running[0] += 1
            peak[0] = max(peak[0], running[0])
        try:
            threading.Event().wait(0.02)
            return fetch(tile)
        finally:
            with lock:
                running[0] -= 1

    service.source.fetch = counted
    base = _tile_in(11.0, 46.8, 10)
    tiles = [(10, base.x + i, base.y + j) for i in range(5) for j in range(4)]
    resps = await asyncio.gather(*(client.get(_url(t)) for t in tiles + tiles[:5]))
    bodies = [await r.read() for r in resps]
    assert [r.status for r in resps] == [200] * 25
    from shaderkit.renderer.terrain.geo import TileId
    for t, body in zip(tiles + tiles[:5], bodies):
        assert body == _png_of(reference, TileId(*t))
    assert 1 <= peak[0] <= 2          # max_tile_jobs
    assert service.generated == 20    # concurrent requests for one tile share its job


@pytest.mark.asyncio
async def test_over_the_queue_503_with_retry_after(dem_client):
    client = await dem_client(max_tile_jobs=1, max_tile_queue=1)
    service = client.app[keys.tiles]
    release = threading.Event()
    fetch = service.source.fetch
    service.source.fetch = lambda tile: (release.wait(10), fetch(tile))[1]
    base = _tile_in(11.0, 46.8, 10)
    first = asyncio.ensure_future(client.get(_url(base)))
    second = asyncio.ensure_future(client.get(_url((10, base.x + 1, base.y))))
    for _ in range(200):
        if len(service._inflight) == 2:
            break
        await asyncio.sleep(0.01)
    busy = await client.get(_url((10, base.x + 2, base.y)))
    assert busy.status == 503 and busy.headers["Retry-After"] == "1"
    assert "being made" in (await busy.json())["error"]
    same = asyncio.ensure_future(client.get(_url(base)))      # joins the job in flight: no 503
    await asyncio.sleep(0.05)
    release.set()
    assert [(await f).status for f in (first, second, same)] == [200, 200, 200]
    assert (await client.get(_url((10, base.x + 2, base.y)))).status == 200


@pytest.mark.asyncio
async def test_disk_cache(dem_client, tmp_path, reference):
    cache = tmp_path / "cache"
    client = await dem_client(tile_cache_dir=str(cache))
    tile = _tile_in(11.5, 47.0, 9)
    body = await (await client.get(_url(tile))).read()
    files = list(cache.glob(f"*/{tile.z}/{tile.x}/{tile.y}.png"))
    assert len(files) == 1 and files[0].read_bytes() == body == _png_of(reference, tile)
    again = await dem_client(tile_cache_dir=str(cache))
    resp = await again.get(_url(tile))
    assert await resp.read() == body and resp.headers["ETag"] == f'"{hashlib.sha256(body).hexdigest()}"'
    assert again.app[keys.tiles].generated == 0         # read back, not made again


@pytest.mark.asyncio
async def test_memory_cache_is_bounded(dem_client):
    client = await dem_client(tile_cache_bytes=8_000)
    base = _tile_in(11.0, 46.8, 10)
    for i in range(8):
        assert (await client.get(_url((10, base.x + i // 2, base.y + i % 2)))).status == 200
    cache = client.app[keys.tiles].cache
    assert 0 < cache.bytes <= 8_000 and len(cache) < 8


@pytest.mark.asyncio
async def test_metadata(dem_client, reference):
    client = await dem_client()
    meta = await (await client.get("/tiles/metadata.json")).json()
    assert meta["scheme"] == "tms" and meta["maxzoom"] == reference.max_zoom and meta["ortho"] is None
    assert meta["bounds_mercator"] == pytest.approx(list(reference.coverage))


# -- a tile folder: files as they are --------------------------------------------------------------
@pytest.fixture(scope="module")
def tile_folder(tmp_path_factory, reference) -> tuple[Path, list]:
    from shaderkit.renderer.terrain.tilesource import write_tile_folder

    root = tmp_path_factory.mktemp("folder")
    base = _tile_in(11.0, 46.8, 9)
    tiles = write_tile_folder(reference, [base, (9, base.x + 1, base.y)], root)
    photo = root / str(base.z) / str(base.x) / f"{base.y}.jpeg"
    photo.write_bytes(b"\xff\xd8\xff\xe0 not decoded, served as it is \xff\xd9")
    return root, tiles


@pytest.mark.asyncio
async def test_folder_serves_its_files_unchanged(aiohttp_client, project, tile_folder):
    root, tiles = tile_folder
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), port=0, watch=False,
                                                          tiles=str(root))))
    for t in tiles:
        resp = await client.get(_url(t))
        assert resp.status == 200
        body = await resp.read()
        assert body == (root / f"{t.z}/{t.x}/{t.y}.png").read_bytes()
        assert resp.headers["ETag"] == f'"{hashlib.sha256(body).hexdigest()}"'
        assert (await client.get(_url(t), headers={"If-None-Match": resp.headers["ETag"]})).status == 304
    t = tiles[0]
    photo = await client.get(_url(t, "jpeg", "ortho"))
    assert photo.status == 200 and photo.content_type == "image/jpeg"
    assert await photo.read() == (root / f"{t.z}/{t.x}/{t.y}.jpeg").read_bytes()
    assert (await client.get(_url(tiles[1], "jpeg", "ortho"))).status == 404
    assert (await client.get(_url((9, t.x + 5, t.y)))).status == 404      # no file
    assert (await client.get("/tiles/3/1/1.png")).status == 404            # no such file either
    # a tile written later is served (a missing file is not remembered)
    late = root / f"{t.z}/{t.x + 2}/{t.y}.png"
    late.parent.mkdir(exist_ok=True)
    late.write_bytes((root / f"{t.z}/{t.x}/{t.y}.png").read_bytes())
    try:
        assert (await client.get(_url((t.z, t.x + 2, t.y)))).status == 200
    finally:
        late.unlink()


def test_config_errors(project, tmp_path, dem_npz):
    base = {"root": str(project), "port": 0, "watch": False}
    with pytest.raises(ServerConfigError, match="exclusive"):
        ServerConfig(**base, dem=str(dem_npz), tiles=str(tmp_path))
    with pytest.raises(ServerConfigError, match="--ortho needs"):
        ServerConfig(**base, ortho=str(tmp_path))
    with pytest.raises(ServerConfigError, match="--tile-cache needs"):
        ServerConfig(**base, tile_cache_dir=str(tmp_path))
    with pytest.raises(ServerConfigError, match="max_tile_jobs"):
        ServerConfig(**base, dem=str(dem_npz), max_tile_jobs=0)
    with pytest.raises(ServerConfigError, match="not found"):
        create_app(ServerConfig(**base, dem=str(tmp_path / "absent.tif")))
    with pytest.raises(ServerConfigError, match="tile folder"):
        create_app(ServerConfig(**base, dem=str(tmp_path)))
    with pytest.raises(ServerConfigError, match="not a tile tree"):
        create_app(ServerConfig(**base, tiles=str(tmp_path)))
    with pytest.raises(ServerConfigError, match="a DEM"):
        create_app(ServerConfig(**base, tiles=str(dem_npz)))
    with pytest.raises(ServerConfigError, match="--ortho"):
        create_app(ServerConfig(**base, dem=str(dem_npz), ortho=str(tmp_path / "absent")))


def test_serve_without_tiles_imports_no_numpy(project):
    code = ("import sys; from shaderkit.server import ServerConfig, create_app; "
            f"create_app(ServerConfig(root={str(project)!r}, port=0, watch=False)); "
            "from shaderkit.cli import build_parser; "
            "a = build_parser().parse_args(['serve', '--dem', 'x.tif', '--ortho', 'o']); "
            "assert (a.dem, a.tiles, a.ortho, a.tile_cache) == ('x.tif', None, 'o', None); "
            "print(sorted(m for m in ('numpy', 'rasterio', 'PIL') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    both = subprocess.run([sys.executable, "-m", "shaderkit.cli", "serve", "--dem", "a", "--tiles", "b"],
                          check=False, capture_output=True, text=True, timeout=60)
    assert both.returncode == 2 and "not allowed with" in both.stderr


# -- never a 500: random paths against a real server -------------------------------------------
@pytest.fixture(scope="module")
def threaded_server(tmp_path_factory, dem_npz):
    """A real server (its own loop, in a thread) for synchronous hypothesis examples."""
    from .live_support import write_project

    root = write_project(tmp_path_factory.mktemp("proj") / "shaders")
    loop = asyncio.new_event_loop()
    started = threading.Event()
    box = {}

    def serve():
        asyncio.set_event_loop(loop)
        box["server"] = loop.run_until_complete(start_server(ServerConfig(
            root=str(root), port=0, watch=False, dem=str(dem_npz))))
        started.set()
        loop.run_forever()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    assert started.wait(30)
    server = box["server"]
    yield server.port
    asyncio.run_coroutine_threadsafe(server.close(), loop).result(30)
    loop.call_soon_threadsafe(loop.stop)
    thread.join(30)
    loop.close()


_NUMBERISH = st.one_of(st.integers(-2 ** 70, 2 ** 70).map(str), st.integers(0, 40).map(str),
                       st.text(max_size=12), st.sampled_from(["", "0", "00", "1e3", "0x1", "٣", "1_0", " 1"]))


@settings(max_examples=150, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(z=_NUMBERISH, x=_NUMBERISH, y=_NUMBERISH, ext=st.sampled_from(["png", "jpeg", "PNG", "", "png/x"]),
       layer=st.sampled_from(["tiles", "ortho"]))
def test_random_tile_paths_never_500(threaded_server, z, x, y, ext, layer):
    path = "/" + "/".join([layer] + [urllib.parse.quote(p, safe="") for p in (z, x, f"{y}.{ext}")])
    conn = http.client.HTTPConnection("127.0.0.1", threaded_server, timeout=30)
    try:
        conn.request("GET", path)
        resp = conn.getresponse()
        resp.read()
    finally:
        conn.close()
    assert resp.status in (200, 400, 403, 404), (path, resp.status)
    if resp.status == 200:
        assert layer == "tiles" and ext == "png"


# -- the real data -------------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_austria_dem_tiles(aiohttp_client, project, austria_dem_path):
    from shaderkit.renderer.terrain.dem import read_geotiff
    from shaderkit.renderer.terrain.demtiles import DemTileSource
    from shaderkit.renderer.terrain.geo import TileId

    reference = DemTileSource(read_geotiff(austria_dem_path))
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), port=0, watch=False,
                                                          dem=str(austria_dem_path))))
    for t in QUAD + [(9, 274, 332), (4, 8, 10)]:
        resp = await client.get(_url(t))
        assert resp.status == 200, (t, await resp.text())
        assert await resp.read() == _png_of(reference, TileId(*t))
        assert (await client.get(_url(t), headers={"If-None-Match": resp.headers["ETag"]})).status == 304
    for path in ("/tiles/7/0/0.png", "/tiles/7/68/20.png", f"/tiles/{reference.max_zoom + 1}/0/0.png"):
        assert (await client.get(path)).status == 404, path


@pytest.mark.asyncio
async def test_alpine_tiles_and_photos_as_files(aiohttp_client, project, tmp_path, alpine_tiles,
                                                austria_dem_path):
    """The original's tiles and photos in a {z}/{x}/{y} folder are served byte for byte."""
    heights, photos = tmp_path / "heights", tmp_path / "photos"
    for z, x, y in QUAD:
        (photos / f"{z}/{x}").mkdir(parents=True, exist_ok=True)
        shutil.copy(alpine_tiles / "quad" / f"{z}_{x}_{y}.jpg", photos / f"{z}/{x}/{y}.jpeg")
    (heights / "7/68").mkdir(parents=True)
    shutil.copy(alpine_tiles / "test-tile-65.png", heights / "7/68/83.png")
    shutil.copy(alpine_tiles / "test-tile-64.png", heights / "7/68/82.png")   # legacy 64 x 64: as it is
    for config in ({"tiles": str(heights), "ortho": str(photos)},
                   {"dem": str(austria_dem_path), "ortho": str(photos)}):
        client = await aiohttp_client(create_app(ServerConfig(root=str(project), port=0, watch=False,
                                                              **config)))
        for z, x, y in QUAD:
            resp = await client.get(f"/ortho/{z}/{x}/{y}.jpeg")
            assert resp.status == 200 and resp.content_type == "image/jpeg"
            assert await resp.read() == (alpine_tiles / "quad" / f"{z}_{x}_{y}.jpg").read_bytes()
        assert (await client.get("/ortho/7/70/83.jpeg")).status == 404
        # ?absent=204 (what /view asks): no photo is 204 No Content, a photo is still 200; a tile
        # outside the grid or a malformed path stays 404
        none = await client.get("/ortho/7/70/83.jpeg?absent=204")
        assert none.status == 204 and await none.read() == b""
        assert (await client.get("/ortho/7/68/83.jpeg?absent=204")).status == 200
        assert (await client.get("/ortho/7/128/0.jpeg?absent=204")).status == 404
        assert (await client.get("/ortho/7/x/0.jpeg?absent=204")).status == 404
        meta = await (await client.get("/tiles/metadata.json")).json()
        assert meta["ortho"] == "/ortho/{z}/{x}/{y}.jpeg" and "absent=204" in meta["ortho_absent"]
        if "tiles" in config:
            for name, y in (("test-tile-65.png", 83), ("test-tile-64.png", 82)):
                resp = await client.get(f"/tiles/7/68/{y}.png")
                assert resp.status == 200 and await resp.read() == (alpine_tiles / name).read_bytes()
            assert (await client.get("/tiles/7/69/83.png")).status == 404
