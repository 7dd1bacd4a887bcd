"""/view's forward frame (``#pipeline=forward``: the FORWARD_SHADING variants, render.js
drawForward) against its deferred frame and against the desktop renderer's forward frame, and the
per-stage timings ``bench pipeline --browser`` reads (``shaderkitView.timeStages``).

Forward and deferred run the same shading code (terrain_shading.glsl), so in one browser they
differ only by the G-buffer round trip (tests/renderer/test_forward.py: octahedral normals,
8-bit albedo).  The page's albedo is a LINEAR-filtered 65 x 65 tint, a float between 8-bit
steps, so the deferred path's RGBA8 albedo target moves most terrain pixels by one step, as a
tile overlay does on the desktop (measured, grossglockner 320 x 180: max 1 step, 38 % of the
pixels): the bound is FORWARD_LSB steps per channel and a mean of FORWARD_MEAN steps.  Against ``Pipeline.render`` with ``forward`` (Mesa llvmpipe) the page's forward frame
differs as its deferred one does (tests/server/test_view_vs_render.py's bounds and reasons).
"""

from __future__ import annotations

import io

import numpy as np
import pytest

from tests.server.test_view import load_view, module_used_server, render_request
from tests.server.test_view_vs_render import MAX_RMSE, MAX_RMSE_TERRAIN, SIZE, VIEWPORT, _preset_query  # noqa: F401

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]

FORWARD_LSB = 2
FORWARD_MEAN = 0.75
STATE = ("() => ({axes: window.shaderkitView.axes, programs: window.shaderkitView.programs,"
         " ignored: window.shaderkitView.urlState.ignored, glError: window.shaderkitView.glError,"
         " hash: location.hash})")


used_server = pytest.fixture(scope="module")(module_used_server)   # the sets are served


async def _shot(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(await page.locator("#view").screenshot())).convert("RGB"), dtype=np.int16)


def _no_errors(console):
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console


async def test_the_forward_frame_matches_the_deferred_one_and_the_renderers(austria_dem_path, gl_context,
                                                                            used_server, browser):
    from shaderkit.renderer.render import SceneRequest

    query = _preset_query("grossglockner")
    page = await browser.new_page()
    console = await load_view(page, used_server + "/view?" + query + "#pipeline=forward")
    state = await page.evaluate(STATE)
    assert state["axes"]["FORWARD_SHADING"] == 1, state
    for name in ("tile", "compose"):
        assert "FORWARD_SHADING=1" in state["programs"][name]["variant"].split(","), state
    assert state["glError"] == 0 and "pipeline=forward" in state["hash"], state
    forward = await _shot(page)

    assert await page.evaluate("() => window.shaderkitView.setPipeline('deferred')") == 0
    await page.wait_for_function("() => window.shaderkitView.programs.tile.variant.includes('FORWARD_SHADING=0')")
    await page.evaluate("() => new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)))")
    deferred = await _shot(page)
    assert "pipeline=deferred" in await page.evaluate("() => location.hash")
    _no_errors(console)
    await page.close()

    diff = np.abs(forward - deferred).max(axis=2)
    report = (f"forward vs deferred in the page: max {diff.max()} steps, mean {diff.mean():.3f}, "
              f"{(diff > 0).mean():.3%} of the pixels differ")
    print(report)
    assert diff.max() <= FORWARD_LSB and diff.mean() <= FORWARD_MEAN, report
    assert forward.std() > 10, "a flat picture: no terrain drawn"

    request = SceneRequest(dem=str(austria_dem_path), preset="grossglockner", size=SIZE, fixed_light=True, url=query)
    frame, settings = render_request(gl_context, request, forward=True)
    assert settings.forward
    squared = (forward - frame.image.astype(np.int16)).astype(np.float64) ** 2
    rmse = float(np.sqrt(squared.mean()))
    print(f"forward frame, page vs renderer: RMSE {rmse:.2f}")
    assert rmse <= MAX_RMSE, rmse


async def test_a_view_the_forward_variants_cannot_draw_stays_deferred(used_server, browser):
    from shaderkit.renderer.scene.urlstate import UrlState, decode_query, default_config, encode_query

    base = decode_query(_preset_query("karwendel"))
    config = {**default_config(), "height_lines_enabled": 1}      # height lines read the G-buffer
    query = encode_query(UrlState(campos=base.campos, lookat=base.lookat, quality=0.5, config=config))
    page = await browser.new_page()
    console = await load_view(page, used_server + "/view?" + query + "#pipeline=forward")
    state = await page.evaluate(STATE)
    assert state["axes"]["FORWARD_SHADING"] == 0 and state["axes"]["HEIGHT_LINES"] == 1, state
    assert "#pipeline" in state["ignored"], state
    _no_errors(console)
    await page.close()


async def test_the_page_times_each_stage_of_either_frame(used_server, browser):
    page = await browser.new_page()
    console = await load_view(page, used_server + "/view?" + _preset_query("grossglockner"))
    deferred = await page.evaluate("() => window.shaderkitView.timeStages(2)")
    assert await page.evaluate("() => window.shaderkitView.setPipeline('forward')") == 1
    forward = await page.evaluate("() => window.shaderkitView.timeStages(2)")
    assert await page.evaluate("() => window.shaderkitView.setPhong(false)") == 0
    flat = await page.evaluate("() => window.shaderkitView.timeStages(1)")
    _no_errors(console)
    assert await page.evaluate("() => window.shaderkitView.glError") == 0
    await page.close()
    for runs, stages in ((deferred, {"atmosphere", "geometry", "compose"}),
                         (forward, {"atmosphere", "background", "geometry", "present"}), (flat, None)):
        for run in runs:
            assert set(run["stages"]) == (stages or {"atmosphere", "background", "geometry", "present"}), run
            assert all(ms >= 0 for ms in run["stages"].values()) and run["total"] >= sum(run["stages"].values()) * 0.99
    assert max(r["stages"]["geometry"] for r in deferred) > 0.5 and max(r["stages"]["geometry"] for r in forward) > 0.5
