"""/view draws the server's ortho photos as the albedo (GET /ortho/{z}/{x}/{y}.jpeg, 404 = none:
the hypsometric tint stays), as the desktop renderer does (renderer/terrain/albedo.py).

The folder: the Austria DEM's pyramid at zoom 0..7 (``cli.py tiles``' builder) plus real ortho
photos (alpine_tiles/quad/{z}_{x}_{y}.jpg, the children of TMS 6/34/41) as {z}/{x}/{y}.jpeg for
three of the quad's tiles; 7/68/83 gets none, so it keeps the tint.  The camera looks north over
the meridian between 7/68/83 (left half of the frame: no photo) and 7/69/83 (right half: a
photo).  The page is compared with itself with every /ortho request answered 404 (the tint
everywhere) and with ``Pipeline.render`` of the same folder and camera (``render --tiles DIR``).
Bounds: see MAX_* (measured values beside them).
"""

from __future__ import annotations

import io
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.server.test_view import SHADERS, load_view, render_request

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

VIEWPORT = {"width": 320, "height": 180}
SIZE = (VIEWPORT["width"], VIEWPORT["height"])
PHOTOS = [(7, 69, 83), (7, 69, 82), (7, 68, 82)]
NO_PHOTO = (7, 68, 83)
# the meridian between 7/68/83 and 7/69/83 (lon 14.0625) runs up the middle of the frame
CAMPOS = (46.55, 14.0625, 90000.0)
LOOKAT = (47.75, 14.0625, 1500.0)
MARGIN = 24                     # columns either side of the middle left out (the seam, perspective)
# bounds in 8-bit steps (measured: see the report in the assertion messages)
# (measured, Chromium/SwiftShader vs Mesa llvmpipe, 2 runs: 0.00, 74.02, 2.73, 0.79; the tint page
# against the renderer over the photo: 73.75)
MAX_TINT_RMSE = 1.0             # page vs page with /ortho 404, over the tile without a photo
MIN_PHOTO_RMSE = 30.0           # the same over the photo: the photo must change the picture
MAX_RENDER_RMSE = 4.0           # page vs the desktop renderer, all pixels (the tint differs: 2.5 as in
                                # test_view_vs_render)
MAX_RENDER_RMSE_PHOTO = 2.0     # page vs the desktop renderer, over the photo


@pytest.fixture(scope="module")
def ortho_folder(austria_dem_path, alpine_tiles, tmp_path_factory) -> Path:
    from shaderkit.renderer.terrain.pyramid import build_pyramid

    root = tmp_path_factory.mktemp("ortho_tiles")
    build_pyramid(austria_dem_path, root, zooms=(0, 7), jobs=1, progress=False)
    for z, x, y in PHOTOS:
        shutil.copy(alpine_tiles / "quad" / f"{z}_{x}_{y}.jpg", root / str(z) / str(x) / f"{y}.jpeg")
    assert (root / "7" / "68" / "83.png").exists() and not (root / "7" / "68" / "83.jpeg").exists()
    return root


def _query() -> str:
    from shaderkit.renderer.scene.urlstate import GeoPoint, UrlState, encode_query

    return encode_query(UrlState(campos=GeoPoint(*CAMPOS), lookat=GeoPoint(*LOOKAT), quality=0.5))


def _render(gl_context, folder: Path, query: str):
    from shaderkit.renderer.render import SceneRequest

    frame, _ = render_request(gl_context, SceneRequest(tiles=str(folder), size=SIZE, fixed_light=True, url=query))
    return frame.image, frame.stats, frame.albedo_kinds


async def _shot(browser, url: str, *, no_ortho: bool = False):
    from PIL import Image

    page = await browser.new_page()
    asked = []
    if no_ortho:
        async def refuse(route):
            asked.append(route.request.url)
            await route.fulfill(status=404, body="no photo")
        await page.route(re.compile(r".*/ortho/\d+/\d+/\d+\.jpeg(\?.*)?$"), refuse)
    else:
        page.on("request", lambda req: asked.append(req.url) if "/ortho/" in req.url else None)
    console = await load_view(page, url)
    info = await page.evaluate("() => ({ortho: window.shaderkitView.ortho, kinds: window.shaderkitView.albedoKinds(),"
                               " glError: window.shaderkitView.glError, tiles: window.shaderkitView.tiles})")
    shot = np.asarray(Image.open(io.BytesIO(await page.locator("#view").screenshot())).convert("RGB"))
    await page.close()
    assert info["glError"] == 0, info
    # the browser logs each 404 as a failed resource load (an error line): the page asks with
    # ?absent=204 so a real server's missing photos log nothing; the routed 404s here are expected
    expected = "Failed to load resource: the server responded with a status of 404"
    assert not [line for line in console if line.startswith(("error", "pageerror", "warning"))
                and not (no_ortho and expected in line)], console
    return shot, info, asked


def _rmse(a, b) -> float:
    return float(np.sqrt(((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean()))


async def test_view_draws_ortho_photos_and_keeps_the_tint_elsewhere(ortho_folder, live, browser, gl_context,
                                                                     tmp_path):
    from PIL import Image

    server = await live(root=str(SHADERS), watch=False, variants="defaults", tiles=str(ortho_folder))
    query = _query()
    url = server.url + "/view?" + query + "#client=chromium-view-ortho"
    photo, info, asked = await _shot(browser, url)
    tint, tint_info, tint_asked = await _shot(browser, url, no_ortho=True)
    reference, stats, kinds = _render(gl_context, ortho_folder, query)

    out = Path(os.environ.get("SHADERKIT_VIEW_SHOT_DIR", tmp_path))
    out.mkdir(parents=True, exist_ok=True)
    for name, image in (("view_ortho", photo), ("view_ortho_404", tint), ("render_ortho", reference)):
        Image.fromarray(image).save(out / f"{name}.png")

    assert info["ortho"]["pattern"] == "ortho/{z}/{x}/{y}.jpeg", info
    assert info["ortho"]["loaded"] >= 2 and info["ortho"]["failed"] == 0, info
    assert info["kinds"]["ortho"] == info["ortho"]["loaded"] and info["kinds"]["tint"] >= 1, info
    assert any("/ortho/7/68/83.jpeg?absent=204" in u for u in asked), asked      # asked for: a 404, tint
    assert any("/ortho/7/69/83.jpeg?absent=204" in u for u in asked), asked
    assert tint_info["ortho"]["loaded"] == 0 and tint_info["kinds"]["ortho"] == 0, tint_info
    assert "ortho" in kinds and "hypsometric" in kinds, kinds

    w = SIZE[0]
    left, right = slice(0, w // 2 - MARGIN), slice(w // 2 + MARGIN, w)
    half = slice(SIZE[1] // 2, 150)      # terrain of 7/68/83 and 7/69/83: no sky, not 7/68/82 (row 160 on)
    tint_left = _rmse(photo[half, left], tint[half, left])
    photo_right = _rmse(photo[half, right], tint[half, right])
    render_all = _rmse(photo, reference)
    render_right = _rmse(photo[half, right], reference[half, right])
    render_tint_right = _rmse(tint[half, right], reference[half, right])
    report = (f"page vs page with /ortho 404: no-photo half {tint_left:.2f}, photo half {photo_right:.2f}; "
              f"page vs render: all {render_all:.2f}, photo half {render_right:.2f} (tint page vs render "
              f"there {render_tint_right:.2f}); mean colour photo half page {photo[half, right].reshape(-1, 3).mean(0).round(1)}"
              f" render {reference[half, right].reshape(-1, 3).mean(0).round(1)} tint "
              f"{tint[half, right].reshape(-1, 3).mean(0).round(1)}; photos {info['ortho']}, tiles {info['tiles']} / "
              f"{stats.tiles}; images in {out}")
    print(report)
    assert tint_left <= MAX_TINT_RMSE, report
    assert photo_right >= MIN_PHOTO_RMSE, report
    assert render_right <= MAX_RENDER_RMSE_PHOTO and render_right < render_tint_right / 2, report
    assert render_all <= MAX_RENDER_RMSE, report
