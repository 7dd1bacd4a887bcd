"""/view against the desktop renderer: the same preset camera, size and settings on the Austria
DEM, the page's canvas (ANGLE on SwiftShader, the served es300 texts) compared with
``Pipeline.render`` in-process (Mesa llvmpipe, what ``cli.py render`` draws, without its
attribution text) by RMSE in 8-bit steps.

Settings are what the page draws: the default variants (vertex normals, Phong on, no SSAO, no
shadows, no height lines), quality 0.5, and the UBO's fixed light (the page without ``date``;
``render --fixed-light``).  The camera goes to both as the same URL query (campos / lookat of
the preset, 6 decimals), so both see the same rounded camera.

Measured (320 x 180, Chromium 156 ANGLE/SwiftShader vs Mesa 22.3.6 llvmpipe; identical over
3 runs):
grossglockner RMSE 2.55 over all pixels, 2.79 over terrain, 0.10 over sky; karwendel 1.75,
2.08, 0.38; the terrain silhouettes disagree on 0.00 % / 0.09 % of the pixels; the tile
counts are equal (19 / 18).  Since the renderer cuts the surface over no data and draws a lit
ground below the horizon beyond the data, and the page reads the tiles' no-data flag (one run
each): grossglockner 2.55 / 2.79 / 0.28, silhouette 0.18 %; karwendel 1.75 / 2.07 / 0.40,
0.12 % (not traced further; within the bounds).  What differs: the albedo (the page tints the 65 x 65 heights and
filters the colours LINEAR, the renderer tints a 256 x 256 bilinear upsample of them, so they
part along the tint's altitude stops, up to ~20 steps in a band), and sub-pixel terrain at the
horizon (rasteriser and float rounding, ~0.1 % of the pixels off by 16..108 steps).  Scale of
a real fault, renderer against itself: a 0.25 degree yaw 2.1..3.2, fragment normals 3.5..3.8,
Phong off 21..23, the preset's date sun instead of the fixed light 38..41.  The bounds below
are ~1.5 x the measured values: they catch wrong shading, light, camera or sky, not sub-pixel
detail.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

from tests.server.test_view import load_view, module_dem_server, render_request

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

VIEWPORT = {"width": 320, "height": 180}
SIZE = (VIEWPORT["width"], VIEWPORT["height"])
# bounds in 8-bit steps (measured: see the docstring)
MAX_RMSE = 4.0            # all pixels          (measured 2.55, 1.75)
MAX_RMSE_TERRAIN = 4.5    # terrain in both     (2.79, 2.08)
MAX_RMSE_SKY = 1.5        # sky in both         (0.10, 0.38)
MAX_SILHOUETTE = 0.005    # terrain in one only (0.0000, 0.0009)
MAX_MEAN_SHIFT = 2.0      # per channel mean    (1.0, 0.3)


dem_server = pytest.fixture(scope="module")(module_dem_server)   # one server for both presets


def _preset_query(name: str) -> str:
    from shaderkit.renderer.scene.presets import preset_camera
    from shaderkit.renderer.scene.urlstate import GeoPoint, UrlState, encode_query
    from shaderkit.renderer.terrain.geo import world_to_lat_lon_alt

    camera = preset_camera(name, SIZE)
    eye, target = (GeoPoint(*(float(v) for v in world_to_lat_lon_alt(p))) for p in (camera.position, camera.target))
    return encode_query(UrlState(campos=eye, lookat=target, quality=0.5))


def _render(gl_context, dem: Path, name: str, query: str):
    from shaderkit.renderer.render import SceneRequest

    frame, settings = render_request(gl_context, SceneRequest(dem=str(dem), preset=name, size=SIZE,
                                                              fixed_light=True, url=query))
    assert (settings.ssao, settings.csm, settings.height_lines, settings.normal_mode, settings.phong) == \
        (False, False, 0, 1, True)                 # what the page draws
    return frame.image, frame.stats.tiles


@pytest.mark.parametrize("name", ["grossglockner", "karwendel"])
async def test_view_matches_the_renderer_for_a_preset(name, austria_dem_path, gl_context, dem_server,
                                                      browser, tmp_path):
    from PIL import Image

    query = _preset_query(name)
    reference, render_tiles = _render(gl_context, austria_dem_path, name, query)
    page = await browser.new_page()
    console = await load_view(page, dem_server + "/view?" + query)
    view_tiles = await page.evaluate("() => window.shaderkitView.tiles")
    sky = np.asarray(await page.evaluate("() => window.shaderkitView.readSky()"), dtype=np.int16)[::-1]
    shot = np.asarray(Image.open(io.BytesIO(await page.locator("#view").screenshot())).convert("RGB"))
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()
    assert shot.shape == reference.shape == (SIZE[1], SIZE[0], 3), (shot.shape, reference.shape)

    out = Path(os.environ.get("SHADERKIT_VIEW_SHOT_DIR", tmp_path))
    out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(shot).save(out / f"view_{name}.png")
    Image.fromarray(reference).save(out / f"render_{name}.png")
    diff = np.abs(shot.astype(np.int16) - reference.astype(np.int16))
    Image.fromarray(np.clip(diff.max(axis=2) * 8, 0, 255).astype(np.uint8)).save(out / f"diff_{name}.png")

    def is_terrain(image):                         # not the sky of its row (as test_view.check_frame)
        return np.abs(image.astype(np.int16) - sky[:, None, :]).max(axis=2) > 12

    terrain_view, terrain_render = is_terrain(shot), is_terrain(reference)
    both, neither = terrain_view & terrain_render, ~terrain_view & ~terrain_render
    squared = diff.astype(np.float64) ** 2
    rmse = float(np.sqrt(squared.mean()))
    rmse_terrain = float(np.sqrt(squared[both].mean()))
    rmse_sky = float(np.sqrt(squared[neither].mean()))
    silhouette = float((terrain_view ^ terrain_render).mean())
    mean_shift = float(np.abs(shot.reshape(-1, 3).mean(0) - reference.reshape(-1, 3).mean(0)).max())
    report = (f"{name}: RMSE {rmse:.2f} (terrain {rmse_terrain:.2f}, sky {rmse_sky:.2f}), silhouette "
              f"{silhouette:.2%}, mean shift {mean_shift:.2f}, terrain {terrain_view.mean():.1%} / "
              f"{terrain_render.mean():.1%}, tiles {view_tiles} / {render_tiles} (view / render); "
              f"images in {out}")
    print(report)
    assert 0.3 < terrain_render.mean() < 0.99 and both.mean() > 0.3, report     # a view of terrain and sky
    assert rmse <= MAX_RMSE and rmse_terrain <= MAX_RMSE_TERRAIN, report
    assert rmse_sky <= MAX_RMSE_SKY and silhouette <= MAX_SILHOUETTE, report
    assert mean_shift <= MAX_MEAN_SHIFT, report
