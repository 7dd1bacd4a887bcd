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

from tests.conftest import unavailable

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

PROJECT_ROOT = Path(__file__).resolve().parents[2]
SHADERS = PROJECT_ROOT / "shaders"
VIEWPORT = {"width": 640, "height": 360}
READY_MS = 180_000


class DemServer:
    """``cli.py serve --root ROOT --dem`` on loopback (``port`` 0: ephemeral); ``url``, ``stop()``."""

    def __init__(self, root: Path, dem: Path, log_path: Path, port: int = 0, variants: str = "defaults"):
        self.log_path = log_path
        with open(log_path, "w") as log:     # a file, not a pipe: the server never blocks on its log
            self.proc = subprocess.Popen(
                [sys.executable, str(PROJECT_ROOT / "cli.py"), "serve", "--root", str(root), "--port", str(port),
                 "--variants", variants, "--dem", str(dem)],
                cwd=PROJECT_ROOT, stdout=log, stderr=subprocess.STDOUT, text=True)
        self.url = None
        deadline = time.monotonic() + 60
        while self.url is None and time.monotonic() < deadline and self.proc.poll() is None:
            found = re.search(r"(http://[^\s/]+)/", log_path.read_text())
            self.url = found and found.group(1)
            time.sleep(0.05)
        if self.url is None:
            text = log_path.read_text()
            self.stop()
            if "--dem" in text and "unrecognized" in text:
                unavailable("`serve --dem` is not there yet: no GET /tiles route (server/tiles.py) to test")
            pytest.fail(f"serve did not start:\n{text}")

    @property
    def port(self) -> int:
        return int(self.url.rsplit(":", 1)[1])

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture
def dem_server(austria_dem_path, tmp_path):
    """``cli.py serve --dem`` of the project's shaders: its base URL."""
    server = DemServer(SHADERS, austria_dem_path, tmp_path / "serve.log")
    try:
        yield server.url
    finally:
        server.stop()


def render_request(gl_context, request, **changes):
    """``Pipeline.render`` of a ``SceneRequest`` as ``cli.py render`` draws it (no attribution
    text), with ``changes`` to the settings built for it: (the frame, the settings drawn)."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    source, _, camera, settings = build_scene(RenderSettings(), request, log=lambda message: None)
    settings = settings.replace(**changes) if changes else settings
    pipeline = Pipeline(gl_context, source)
    try:
        frame = pipeline.render(camera, settings)
    finally:
        pipeline.release()
    assert gl_context.error == "GL_NO_ERROR"
    return frame, settings


def module_dem_server(austria_dem_path, tmp_path_factory, variants: str = "defaults"):
    """One ``cli.py serve --dem`` of the project's shaders for a module's tests: its base URL
    (a module wraps it: ``dem_server = pytest.fixture(scope="module")(module_dem_server)``)."""
    server = DemServer(SHADERS, austria_dem_path, tmp_path_factory.mktemp("serve") / "serve.log", variants=variants)
    try:
        yield server.url
    finally:
        server.stop()


def module_used_server(austria_dem_path, tmp_path_factory):
    """``module_dem_server`` with ``--variants used``: what the manifest's sets and toggles reach
    (the overlays, the effect sets, [sets.pipeline.forward]); wrapped the same way."""
    yield from module_dem_server(austria_dem_path, tmp_path_factory, variants="used")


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
    for name in ("main.js", "camera.js", "tiles.js", "render.js", "urlstate.js"):
        resp = await client.get(f"/view/{name}")
        assert resp.status == 200 and resp.content_type == "text/javascript", name
        again = await client.get(f"/view/{name}", headers={"If-None-Match": resp.headers["ETag"]})
        assert again.status == 304
    for bad in ("missing.js", "..%2Fkeys.py", "Main.js", "main.js.map", "x.py"):
        assert (await client.get(f"/view/{bad}")).status == 404, bad


# -- hot reload, driver reports, URL state -------------------------------------------------------
TINT = "    out_color.rgb *= vec3(1.0, 0.3, 0.3);   // test: tint the frame red\n"
BROKEN = "    out_color.rgb *= view_test_undefined_tint;\n"


def _insert_before_end_of_main(path: Path, line: str) -> int:
    """``line`` inserted before the file's last ``}`` (the end of main); returns its 1-based number."""
    lines = path.read_text().splitlines(keepends=True)
    end = max(i for i, text in enumerate(lines) if text.startswith("}"))
    lines.insert(end, line)
    path.write_text("".join(lines))
    return end + 1


async def _wait(page, expression: str, timeout_ms: float, what: str):
    from playwright.async_api import TimeoutError as PlaywrightTimeout

    try:
        await page.wait_for_function(expression, timeout=timeout_ms)
    except PlaywrightTimeout:
        state = await page.evaluate("() => [document.body.dataset.state, document.body.dataset.revision,"
                                    " document.getElementById('message').textContent, window.shaderkitView.events]")
        pytest.fail(f"{what} not within {timeout_ms / 1000:g} s: {state}")


async def _mean_colour(page) -> np.ndarray:
    return np.asarray(await page.evaluate("() => window.shaderkitView.meanColour()"))


async def test_view_hot_reloads_compose_keeps_the_last_good_program_and_reports(
        austria_dem_path, browser, tmp_path):
    root = tmp_path / "shaders"
    shutil.copytree(SHADERS, root, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    server = DemServer(root, austria_dem_path, tmp_path / "serve.log")
    try:
        page = await browser.new_page()
        console = await load_view(page, server.url + "/view?client=chromium-reload")
        revision = int(await page.evaluate("() => document.body.dataset.revision"))
        before = await _mean_colour(page)

        # a good edit: the frame turns red within ~2 s of the save
        compose = root / "compose.frag"
        original = compose.read_text()
        saved = time.monotonic()
        _insert_before_end_of_main(compose, TINT)
        await _wait(page, f"() => Number(document.body.dataset.revision) > {revision}", 10_000, "a new revision")
        await _wait(page, f"() => {{ const c = window.shaderkitView.meanColour();"
                          f" return c[1] < {before[1] * 0.6} && c[2] < {before[2] * 0.6}; }}", 10_000, "the red tint")
        took = time.monotonic() - saved
        tinted = await _mean_colour(page)
        print(f"edit -> tinted frame: {took:.2f} s")
        assert took < 3.0, f"the edit showed after {took:.2f} s"
        assert abs(tinted[0] - before[0]) < 0.1 * before[0] + 2, (before, tinted)
        assert await page.evaluate("() => document.body.dataset.state") == "ready"
        revision = int(await page.evaluate("() => document.body.dataset.revision"))
        compiled = [r for r in await page.evaluate("() => window.shaderkitView.reports")
                    if r["revision"] == revision and r["kind"] == "compile"]
        assert [r["program"] for r in compiled] == ["compose"], compiled   # only the changed identity

        # a broken edit: the mapped error over the canvas, the tinted (last good) frame stays
        compose.write_text(original)
        line = _insert_before_end_of_main(compose, BROKEN)
        await _wait(page, "() => document.body.dataset.state === 'error'", 10_000, "the error overlay")
        text = await page.text_content("#message")
        assert await page.is_visible("#message")
        assert f"compose.frag:{line}" in text, text
        assert "view_test_undefined_tint" in text, text          # the source line under the location
        assert "last good" in text, text
        await page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
        kept = await _mean_colour(page)
        assert np.abs(kept - tinted).max() < 3, (kept, tinted)   # still drawn with the tinted program

        # fixed: the overlay goes, the state is ready again, the untinted frame is back
        compose.write_text(original)
        await _wait(page, "() => document.body.dataset.state === 'ready'", 10_000, "ready after the fix")
        assert await page.is_hidden("#message")
        await _wait(page, f"() => window.shaderkitView.meanColour()[1] > {before[1] * 0.9}", 10_000, "the untinted frame")

        # driver reports: vendor/renderer, the compile logs, the frame timings (a note on compose)
        await _wait(page, "() => window.shaderkitView.timings.length >= 3", 10_000, "frame timings")
        import aiohttp

        async with aiohttp.ClientSession() as http, \
                http.get(server.url + "/diagnostics?client=chromium-reload") as resp:
            board = await resp.json()
        (entry,) = board["clients"]
        assert entry["vendor"] and entry["renderer"], entry
        assert "SwiftShader" in entry["renderer"] or "Google" in entry["vendor"], entry
        notes = [d["message"] for r in entry["reports"] for d in r["diagnostics"] if "frame timings" in d["message"]]
        assert notes and re.search(r"5 frames, draw \+ gl.finish \+ 1-pixel readPixels [\d. ]+ ms", notes[0]), notes
        assert {r["program"] for r in entry["reports"]} >= {"atmosphere_bg", "tile", "compose"}
        posted = await page.evaluate("() => window.shaderkitView.reports")
        assert all(r["status"] == 200 for r in posted), posted

        # a server restart (new epoch, same port): the page reconnects and reloads by itself
        old_epoch = await page.evaluate("() => document.body.dataset.epoch")
        port = server.port
        assert not [line for line in console if line.startswith(("error", "pageerror"))], console
        down = len(console)
        server.stop()
        await _wait(page, "() => window.shaderkitView.events === 'reconnecting'", 10_000, "the dropped stream")
        server = DemServer(root, austria_dem_path, tmp_path / "serve2.log", port=port)
        await _wait(page, f"() => document.body.dataset.epoch && document.body.dataset.epoch !== '{old_epoch}'",
                    30_000, "the new server life")
        # while the server was down the browser may log its refused reconnects: nothing else
        assert all("ERR_CONNECTION_REFUSED" in line for line in console[down:]
                   if line.startswith(("error", "pageerror"))), console[down:]
        del console[down:]
        _insert_before_end_of_main(compose, TINT)
        await _wait(page, f"() => window.shaderkitView.meanColour()[1] < {before[1] * 0.6}", 10_000,
                    "an edit after the restart")
        assert not [line for line in console if line.startswith(("error", "pageerror"))], console
        await page.close()
    finally:
        server.stop()


async def _orbit(page, wheel: float = 0.0) -> None:
    """A left drag across the canvas (and a wheel turn), then the throttled last URL write."""
    box = await page.locator("#view").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    written = await page.evaluate("() => window.shaderkitView.urlState.written || 0")
    await page.mouse.move(x, y)
    await page.mouse.down()
    for step in range(1, 11):
        await page.mouse.move(x + 8 * step, y + 2 * step)
        await asyncio.sleep(0.03)
    await page.mouse.up()
    if wheel:
        await page.mouse.wheel(0, wheel)
    await page.wait_for_function(f"() => (window.shaderkitView.urlState.written || 0) > {written}", timeout=5_000)
    await asyncio.sleep(0.4)                       # the throttled last write


def _url_decode(query: str) -> dict:
    import json

    out = subprocess.run([sys.executable, str(PROJECT_ROOT / "cli.py"), "url", "decode", "--json", query],
                         cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=60, check=False)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


async def test_view_reads_and_keeps_the_url_state(dem_server, browser):
    encoded = (await asyncio.to_thread(
        subprocess.run, [sys.executable, str(PROJECT_ROOT / "cli.py"), "url", "encode"],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=60, check=True)).stdout.strip()
    config = dict(part.split("=", 1) for part in encoded.split("&"))["config"]
    query = (f"config={config}&campos=47.068000_12.690000_4200.00&lookat=47.074000_12.695000_3400.00"
             f"&date=2022-11-14T11%3A45%3A02&quality=0.5")
    given = _url_decode(query)
    page = await browser.new_page()
    console = await load_view(page, dem_server + "/view?" + query)
    state = await page.evaluate("() => window.shaderkitView.urlState")
    assert state["config"]["phong_enabled"] == 0 and state["config"]["amb_light"] == [1, 1, 1, 0.5]
    assert state["ignored"] == [], state        # the default config draws the default variants

    # date -> the sun of the original's suncalc at the camera, in Europe/Vienna wall-clock time
    from shaderkit.renderer.scene.sun import light_direction, suncalc_angles, utc_seconds

    t = utc_seconds("2022-11-14T11:45:02", "Europe/Vienna")
    assert state["sun"]["utc"] == "2022-11-14T10:45:02.000Z"
    az, zenith = suncalc_angles(t, state["sun"]["lat"], state["sun"]["lon"])
    assert abs(state["sun"]["azimuth"] - float(az)) < 1e-6 and abs(state["sun"]["zenith"] - float(zenith)) < 1e-6
    np.testing.assert_allclose(state["sun"]["dir"], light_direction(az, zenith), atol=1e-9)

    await _orbit(page)
    url = page.url
    after = _url_decode(url)
    assert after["campos"] != given["campos"], (url, given)
    assert abs(after["campos"]["alt"] - given["campos"]["alt"]) < 1500   # an orbit, not a jump
    assert after["lookat"] == given["lookat"], (after["lookat"], given["lookat"])   # lat_lon_alt, same point
    assert re.search(r"lookat=-?\d+\.\d{6}_-?\d+\.\d{6}_-?\d+\.\d{2}(&|$)", url), url
    assert after["quality"] == 0.5 and after["config"] == given["config"] and after["date"] == given["date"]
    shown = await page.evaluate("() => window.shaderkitView.camera")
    assert f"campos={shown['campos']}" in url, (shown, url)
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()


def _assert_points_close(decoded: dict, points: dict, what: str) -> None:
    """lat/lon within the URL's 6 decimals (5e-7 deg, ~5 cm), alt within its 2 (5 mm)."""
    for key in ("campos", "lookat"):
        lat, lon, alt = points[key]
        got = decoded[key]
        assert abs(got["lat"] - lat) <= 6e-7 and abs(got["lon"] - lon) <= 6e-7, (what, key, got, points[key])
        assert abs(got["alt"] - alt) <= 6e-3, (what, key, got, points[key])


async def test_the_views_own_url_decodes_with_the_cli_after_the_camera_moves(dem_server, browser):
    """The address bar is the original's format (config, campos, lookat, date, quality) after any
    move; the page's own keys (client, maxzoom), given in the query as older links did, move to
    the fragment, and the URL read back decodes with the real CLI to the camera the page has."""
    import aiohttp

    async with aiohttp.ClientSession() as http, http.get(dem_server + "/tiles/metadata.json") as resp:
        dem_maxzoom = (await resp.json())["maxzoom"]
    start = ("campos=47.068000_12.690000_4200.00&lookat=47.074000_12.695000_3400.00&quality=0.5"
             "&client=chromium-url&maxzoom=11")
    page = await browser.new_page()
    console = await load_view(page, dem_server + "/view?" + start)
    url = page.url
    query, _, fragment = url.partition("#")
    assert "client=" not in query and "maxzoom=" not in query, url
    assert dict(p.split("=", 1) for p in fragment.split("&")) == {"client": "chromium-url", "maxzoom": "11"}, url
    settings = await page.evaluate("() => window.shaderkitView.settings")
    assert settings == {"client": "chromium-url", "quality": 0.5, "maxZoom": min(11, dem_maxzoom)}, settings
    _assert_points_close(await asyncio.to_thread(_url_decode, url),
                         await page.evaluate("() => window.shaderkitView.viewPoints()"), "before a move")

    await _orbit(page, wheel=-300)                 # orbit, then zoom in towards the look-at point
    url = page.url
    decoded = await asyncio.to_thread(_url_decode, url)
    points = await page.evaluate("() => window.shaderkitView.viewPoints()")
    _assert_points_close(decoded, points, "after the move")
    assert abs(decoded["campos"]["lat"] - 47.068) > 1e-4 or abs(decoded["campos"]["lon"] - 12.69) > 1e-4, url
    keys = [part.split("=", 1)[0] for part in url.split("?", 1)[1].split("#", 1)[0].split("&")]
    assert keys == ["campos", "lookat", "quality"], url
    assert url.endswith("#client=chromium-url&maxzoom=11"), url

    # the URL read back opens the same view, with the page's settings from the fragment
    again = await browser.new_page()
    console_again = await load_view(again, url)
    _assert_points_close(decoded, await again.evaluate("() => window.shaderkitView.viewPoints()"), "reopened")
    assert (await again.evaluate("() => window.shaderkitView.settings"))["client"] == "chromium-url"
    assert again.url == url, (again.url, url)      # nothing to tidy: the query is already the original's
    for lines in (console, console_again):
        assert not [line for line in lines if line.startswith(("error", "pageerror"))], lines
    await again.close()
    await page.close()
