"""/view at the DEM's edge (issue 15, item 3): the page cuts the terrain over no data as the
desktop renderer does.  ``serve --dem`` writes B = 255 on the height PNG's no-data samples
(server/tiles.py, heights.with_nodata_flag); tiles.js decodes them into a mask and render.js
uploads such a tile as RG16UI with G = 1 there, which the ES tile shaders discard.

The camera stands above the Julian Alps at 46.30 N and looks south past the Austria DEM's
southern edge (46.078 N): the tiles reaching past it carry heights clamped at the edge.  The
G-buffer's terrain share of the page with the flag against the same page with B cleared by a
Playwright route (the tiles before the flag), and both against the desktop renderer with and
without masks (MasksDropped), at 320 x 180 (Chromium ANGLE/SwiftShader vs Mesa llvmpipe).
Measured (Chromium 156 ANGLE/SwiftShader, Mesa llvmpipe): the page 0.4023 with the flag, 0.4536
with B cleared (and with the page's code before the flag: 0.4536); the renderer 0.4023 with its
masks, 0.4538 without; 8 tiles, 5 of them masked.  Bounds: the page within 0.01 of the renderer
(the two rasterisers' silhouettes agree to ~0.1-0.2 % of the pixels, test_view_vs_render) and
the cut at least 0.03 below the uncut share (measured 0.051).
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from tests.server.test_view import load_view, module_dem_server

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

VIEWPORT = {"width": 320, "height": 180}
SIZE = (VIEWPORT["width"], VIEWPORT["height"])
CAMPOS, LOOKAT = (46.30, 13.6, 3200.0), (45.95, 13.6, 1200.0)
MAX_SHARE_DIFF = 0.01      # page vs renderer, terrain share of the frame
MIN_CUT = 0.03             # uncut share - cut share


dem_server = pytest.fixture(scope="module")(module_dem_server)


def _query() -> str:
    from shaderkit.renderer.scene.urlstate import GeoPoint, UrlState, encode_query

    return encode_query(UrlState(campos=GeoPoint(*CAMPOS), lookat=GeoPoint(*LOOKAT), quality=0.5))


def _render_shares(gl_context, dem, query: str) -> dict:
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings
    from tests.renderer.pipeline_support import MasksDropped

    request = SceneRequest(dem=str(dem), size=SIZE, fixed_light=True, url=query)
    source, _, camera, settings = build_scene(RenderSettings(), request, log=lambda message: None)
    shares = {}
    for name, s in (("cut", source), ("uncut", MasksDropped(source))):
        pipeline = Pipeline(gl_context, s)
        try:
            frame = pipeline.render(camera, settings)
            position = pipeline.targets.gbuffer.read_all("position")
        finally:
            pipeline.release()
        shares[name] = float((position[..., 3] > 0).mean())
        if name == "cut":
            shares["masked_tiles"] = sum(source.fetch(t).valid is not None for t in frame.tiles)
    return shares


async def _clear_blue(route):
    """The server's tile with B = 0 everywhere: the height PNG as it was before the flag."""
    from PIL import Image

    response = await route.fetch()
    body = await response.body()
    if response.status != 200:
        await route.fulfill(response=response)
        return
    rgb = np.array(Image.open(io.BytesIO(body)).convert("RGB"))
    rgb[..., 2] = 0
    out = io.BytesIO()
    Image.fromarray(rgb, "RGB").save(out, format="PNG")
    await route.fulfill(response=response, body=out.getvalue())


async def _view_share(browser, url: str, clear_blue: bool) -> dict:
    page = await browser.new_page()           # VIEWPORT: the browser fixture
    if clear_blue:
        await page.route("**/tiles/*/*/*.png", _clear_blue)
    console = await load_view(page, url)
    info = await page.evaluate("() => ({share: window.shaderkitView.terrainShare(), tiles: window.shaderkitView.tiles,"
                               " glError: window.shaderkitView.glError})")
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()
    assert info["glError"] == 0 and info["tiles"] > 0, info
    return info


async def test_view_cuts_the_terrain_beyond_the_dems_edge(austria_dem_path, gl_context, dem_server, browser):
    query = _query()
    render = _render_shares(gl_context, austria_dem_path, query)
    url = dem_server + "/view?client=chromium-nodata&" + query
    cut = await _view_share(browser, url, clear_blue=False)
    uncut = await _view_share(browser, url, clear_blue=True)
    report = (f"terrain share: view {cut['share']:.4f} (B cleared {uncut['share']:.4f}), renderer "
              f"{render['cut']:.4f} (masks dropped {render['uncut']:.4f}); tiles {cut['tiles']}, "
              f"{render['masked_tiles']} of the renderer's with a mask")
    print(report)
    assert render["masked_tiles"] > 0 and render["uncut"] - render["cut"] >= MIN_CUT, report
    assert abs(cut["share"] - render["cut"]) <= MAX_SHARE_DIFF, report
    assert abs(uncut["share"] - render["uncut"]) <= MAX_SHARE_DIFF, report
    assert uncut["share"] - cut["share"] >= MIN_CUT, report
