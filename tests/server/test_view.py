"""/view, the WebGL2 renderer, in real headless Chromium (ANGLE on SwiftShader): the served es300
texts of atmosphere_bg, tile and compose compiled, the UBOs filled, tiles selected and fetched
from GET /tiles/{z}/{x}/{y}.png, the G-buffer drawn (EXT_color_buffer_float) and composed.

Needs Debian's ``chromium``, the ``playwright`` package and the Austria DEM in ../shared/data:
skipped with the reason locally, a failure under CI=true (as test_browser.py and the renderer's
data tests).  ``test_view_draws_the_servers_tiles`` runs ``cli.py serve --dem`` (the /tiles route of
server/tiles.py); ``test_view_draws_terrain_from_tiles_made_here`` serves the same DEM's tiles to
the page through Playwright's request routing, made by the renderer's own DemTileSource, so the
page's decoding is checked against the Python encoding whether or not the route is there.
"""

from __future__ import annotations

import asyncio
import importlib.util
import io
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

PROJECT_ROOT = Path(__file__).resolve().parents[2]
AUSTRIA_DEM = PROJECT_ROOT.parent / "shared" / "data" / "austria_dem_wgs84.tif"
SHADERS = PROJECT_ROOT / "shaders"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"]
VIEWPORT = {"width": 640, "height": 360}
READY_MS = 180_000


def _unavailable(reason: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (required when CI=true)", pytrace=False)
    pytest.skip(reason)


def chromium_path() -> str | None:
    for candidate in (shutil.which("chromium"), "/usr/bin/chromium"):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


@pytest.fixture(scope="session")
def austria_dem_path() -> Path:    # the name marks the tests `data` (tests/conftest.py)
    if not AUSTRIA_DEM.exists():
        _unavailable(f"real terrain data not available: {AUSTRIA_DEM} is absent (../shared/data)")
    return AUSTRIA_DEM


@pytest_asyncio.fixture
async def browser(tmp_path):
    """A fresh headless Chromium (own user-data-dir), closed after the test."""
    if importlib.util.find_spec("playwright") is None:
        _unavailable("the playwright Python package is not installed (pip install playwright)")
    executable = chromium_path()
    if executable is None:
        _unavailable("chromium is not installed (apt-get install chromium)")
    from playwright.async_api import async_playwright

    async with async_playwright() as pw:
        context = await pw.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"), executable_path=executable, headless=True,
            args=CHROMIUM_FLAGS, viewport=VIEWPORT, device_scale_factor=1)
        try:
            yield context
        finally:
            await context.close()


@pytest.fixture
def dem_server(austria_dem_path, tmp_path):
    """``cli.py serve --dem`` on loopback, ephemeral port: its base URL."""
    log_path = tmp_path / "serve.log"
    with open(log_path, "w") as log:     # a file, not a pipe: the server never blocks on its log
        proc = subprocess.Popen(
            [sys.executable, str(PROJECT_ROOT / "cli.py"), "serve", "--root", str(SHADERS), "--port", "0",
             "--variants", "defaults", "--dem", str(austria_dem_path)],
            cwd=PROJECT_ROOT, stdout=log, stderr=subprocess.STDOUT, text=True)
    url = None
    deadline = time.monotonic() + 60
    while url is None and time.monotonic() < deadline and proc.poll() is None:
        found = re.search(r"(http://[^\s/]+)/", log_path.read_text())
        url = found and found.group(1)
        time.sleep(0.05)
    try:
        if url is None:
            text = log_path.read_text()
            if "--dem" in text and "unrecognized" in text:
                _unavailable("`serve --dem` is not there yet: no GET /tiles route (server/tiles.py) to test")
            pytest.fail(f"serve did not start:\n{text}")
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


async def load_view(page, url: str) -> list[str]:
    console = []
    page.on("console", lambda msg: console.append(f"{msg.type}: {msg.text}"))
    page.on("pageerror", lambda err: console.append(f"pageerror: {err}"))
    from playwright.async_api import TimeoutError as PlaywrightTimeout

    await page.goto(url)
    try:
        await page.wait_for_function("() => ['ready', 'error'].includes(document.body.dataset.state)",
                                     timeout=READY_MS)
    except PlaywrightTimeout:
        state = await page.evaluate("() => [document.body.dataset.state, window.shaderkitView]")
        pytest.fail(f"/view not ready within {READY_MS / 1000:g} s: {state}; console: {console}")
    state = await page.evaluate("() => document.body.dataset.state")
    message = await page.text_content("#message")
    assert state == "ready", f"state {state}: {message}; console: {console}"
    return console


async def check_frame(page, console: list[str], shot: Path) -> dict:
    info = await page.evaluate("() => ({glError: window.shaderkitView.glError, tiles: window.shaderkitView.tiles,"
                               " frames: window.shaderkitView.frames, share: window.shaderkitView.terrainShare(),"
                               " sky: window.shaderkitView.readSky(), revision: document.body.dataset.revision,"
                               " camera: window.shaderkitView.camera})")
    assert info["glError"] == 0, info["glError"]
    assert info["tiles"] > 0 and int(info["revision"]) >= 1
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.screenshot(path=str(shot))
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("RGB"), dtype=np.int16)
    h, w, _ = image.shape
    assert (w, h) == (VIEWPORT["width"], VIEWPORT["height"])
    sky = np.asarray(info["sky"], dtype=np.int16)[::-1]          # GL rows bottom-up -> image rows
    assert sky.shape == (h, 3)
    differs = np.abs(image - sky[:, None, :]).max(axis=2) > 12  # not the sky of its row
    share = float(differs.mean())
    # the grossglockner view: mountains fill the lower part of the frame, sky above them
    assert share > 0.3, f"only {share:.1%} of the pixels are not sky"
    assert 0.3 < info["share"] < 0.999, info["share"]           # the G-buffer agrees: terrain and sky
    assert abs(share - info["share"]) < 0.1, (share, info["share"])
    assert not differs[: h // 10].all(), "no sky at the top of the frame"
    return {**info, "screen_share": share}


async def test_view_draws_the_servers_tiles(dem_server, browser, tmp_path):
    page = await browser.new_page()
    console = await load_view(page, dem_server + "/view?client=chromium-view")
    shot = Path(os.environ.get("SHADERKIT_VIEW_SHOT_DIR", tmp_path)) / "view_server_tiles.png"
    await check_frame(page, console, shot)
    await page.close()


def _png(rgb: np.ndarray) -> bytes:
    from PIL import Image

    out = io.BytesIO()
    Image.fromarray(rgb, "RGB").save(out, format="PNG")
    return out.getvalue()


async def test_view_draws_terrain_from_tiles_made_here(austria_dem_path, live, browser, tmp_path):
    from shaderkit.renderer.terrain.dem import read_geotiff
    from shaderkit.renderer.terrain.demtiles import DemTileSource
    from shaderkit.renderer.terrain.geo import TileId

    source = DemTileSource(read_geotiff(austria_dem_path))
    server = await live(root=str(SHADERS), watch=False, variants="defaults")
    served = []

    async def tiles(route):
        z, x, y = (int(v) for v in re.search(r"/tiles/(\d+)/(\d+)/(\d+)\.png$", route.request.url).groups())
        if z > source.max_zoom or not (0 <= x < 1 << z and 0 <= y < 1 << z):
            await route.fulfill(status=404, body="no tile")
            return
        data = await asyncio.get_running_loop().run_in_executor(None, source.fetch, TileId(z, x, y))
        if data.empty:
            await route.fulfill(status=404, body="no data")
            return
        served.append((z, x, y))
        await route.fulfill(status=200, body=_png(data.height_rgb), content_type="image/png")

    cover = source.coverage
    metadata = {"scheme": "tms", "tile_size": 65, "minzoom": 0, "maxzoom": source.max_zoom,
                "bounds_mercator": [cover.xmin, cover.ymin, cover.xmax, cover.ymax]}
    page = await browser.new_page()
    await page.route(re.compile(r".*/tiles/\d+/\d+/\d+\.png$"), tiles)
    await page.route(re.compile(r".*/tiles/metadata\.json$"),
                     lambda route: route.fulfill(status=200, json=metadata))
    console = await load_view(page, server.url + "/view?client=chromium-view-routed")
    shot = Path(os.environ.get("SHADERKIT_VIEW_SHOT_DIR", tmp_path)) / "view_routed_tiles.png"
    info = await check_frame(page, console, shot)
    assert max(z for z, _, _ in served) == source.max_zoom     # refined down to where the DEM ends
    assert info["tiles"] <= len(served)
    await page.close()


async def test_the_view_page_and_its_modules_are_served_strictly(aiohttp_client):
    from shaderkit.server import ServerConfig, create_app

    client = await aiohttp_client(create_app(ServerConfig(root=str(SHADERS), port=0, watch=False)))
    resp = await client.get("/view")
    assert resp.status == 200 and resp.content_type == "text/html"
    assert resp.headers["Cache-Control"] == "no-store"
    csp = resp.headers["Content-Security-Policy"]
    assert "default-src 'none'" in csp and "script-src 'self'" in csp and "connect-src 'self'" in csp
    assert 'type="module" src="view/main.js"' in await resp.text()
    for name in ("main.js", "camera.js", "tiles.js", "render.js"):
        resp = await client.get(f"/view/{name}")
        assert resp.status == 200 and resp.content_type == "text/javascript", name
        again = await client.get(f"/view/{name}", headers={"If-None-Match": resp.headers["ETag"]})
        assert again.status == 304
    for bad in ("missing.js", "..%2Fkeys.py", "Main.js", "main.js.map", "x.py"):
        assert (await client.get(f"/view/{bad}")).status == 404, bad
