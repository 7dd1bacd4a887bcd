"""/view's height apron and its ground beyond the data, against the desktop's code.

* apron.js / tiles.js ``withApron`` and ``apronFlags`` equal ``renderer/terrain/apron.py``
  ``with_apron`` and ``passes_geometry.with_nodata_channel``'s ring on hard cases: missing sides
  (extrapolated), extrapolation clamped at 0 and 65535, the corners;
* on a ready page every loaded tile draws with its apron (its four neighbours fetched, or known
  to be absent) and no neighbour fetch is left;
* the plane beyond the data (``groundHeight``) is at the height ``Pipeline.render`` puts it for
  the same view (the same tiles: passes_geometry.ground_height).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.server.test_view import load_view, module_dem_server
from tests.server.test_view_vs_render import SIZE, VIEWPORT, _preset_query  # noqa: F401

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

dem_server = pytest.fixture(scope="module")(module_dem_server)

APRON_JS = """async ([raw, sides, flags]) => {
  const m = await import("/view/tiles.js");
  const arr = (a) => (a === null ? null : Uint16Array.from(a));
  const neighbours = Object.fromEntries(Object.entries(sides).map(([k, v]) => [k, arr(v)]));
  return { texels: Array.from(m.withApron(Uint16Array.from(raw), neighbours)),
           flags: Array.from(m.apronFlags(Uint8Array.from(flags))) };
}"""


def _cases():
    rng = np.random.default_rng(7)
    n = 65
    steep = np.tile(np.arange(n, dtype=np.int64) * 1500, (n, 1))            # 2 h - h' beyond 65535
    steep = np.clip(steep, 0, 65535).astype(np.uint16)
    yield "random, all sides", rng.integers(0, 65536, (n, n), dtype=np.uint16), {
        s: rng.integers(0, 65536, (n, n), dtype=np.uint16) for s in ("north", "south", "east", "west")}
    yield "none: extrapolated and clamped", steep, {}
    yield "east and south missing", rng.integers(0, 9000, (n, n), dtype=np.uint16), {
        "north": rng.integers(0, 9000, (n, n), dtype=np.uint16), "west": rng.integers(0, 9000, (n, n), dtype=np.uint16)}
    yield "towards zero", np.fliplr(steep).copy(), {"north": steep}


async def test_the_pages_apron_equals_the_desktops(dem_server, browser):
    from shaderkit.renderer.gpu.passes_geometry import with_nodata_channel
    from shaderkit.renderer.terrain.apron import with_apron

    page = await browser.new_page()
    await load_view(page, dem_server + "/view?" + _preset_query("grossglockner"))
    rng = np.random.default_rng(3)
    for name, raw, neighbours in _cases():
        valid = rng.random(raw.shape) > 0.2
        sides = {s: (neighbours[s].ravel().tolist() if s in neighbours else None)
                 for s in ("north", "south", "east", "west")}
        got = await page.evaluate(APRON_JS, [raw.ravel().tolist(), sides, (~valid).astype(np.uint8).ravel().tolist()])
        expected = with_apron(raw, neighbours)
        texels = np.asarray(got["texels"], dtype=np.uint16).reshape(expected.shape)
        assert np.array_equal(texels, expected), (name, np.argwhere(texels != expected)[:5])
        ring = with_nodata_channel(expected, valid)[..., 1]
        assert np.array_equal(np.asarray(got["flags"]).reshape(ring.shape), ring), name
    await page.close()


async def test_a_ready_page_draws_every_tile_with_its_apron_and_the_renderers_ground(
        austria_dem_path, gl_context, dem_server, browser):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    query = _preset_query("grossglockner")
    page = await browser.new_page()
    console = await load_view(page, dem_server + "/view?" + query)
    aprons = await page.evaluate("() => window.shaderkitView.aprons()")
    tiles = await page.evaluate("() => window.shaderkitView.tiles")
    ground = await page.evaluate("() => window.shaderkitView.groundHeight()")
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()
    assert aprons["waiting"] == 0 and aprons["fetching"] == 0, aprons
    assert aprons["made"] >= tiles > 0, (aprons, tiles)

    request = SceneRequest(dem=str(austria_dem_path), preset="grossglockner", size=SIZE, fixed_light=True, url=query)
    source, _, camera, settings = build_scene(RenderSettings(), request, log=lambda message: None)
    pipeline = Pipeline(gl_context, source)
    try:
        frame = pipeline.render(camera, settings)
        expected = pipeline.last_ground_height
    finally:
        pipeline.release()
    assert frame.stats.tiles == tiles, (frame.stats.tiles, tiles)   # the same tiles, so the same cut
    assert expected > 100.0, expected                                 # the view reaches the data's edge
    assert ground == pytest.approx(expected, rel=1e-6, abs=1e-3), (ground, expected)
