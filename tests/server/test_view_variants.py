"""/view draws the variant the URL's config asks for (server/static/view/urlstate.js AXIS_FIELDS,
variants.js variantFor), and O / Shift+O switch overlays live, keeping the address bar's config
in step; in real headless Chromium (ANGLE on SwiftShader) against ``Pipeline.render`` (Mesa
llvmpipe, what ``render --url`` draws) of the same URL at 320 x 180, as test_view_vs_render.py.

The server runs ``--variants used`` (what the manifest's sets and toggles reach: every overlay,
normal mode, curtain mode and the height-line sets), in the matrix format.  Each program the page
draws must be the variant the desktop renderer picks for the same URL
(``RenderSettings.axis_values`` normalized by the manifest's constraints): the program hash is
compared, then the pixels by RMSE (bounds: see the constants).
"""

from __future__ import annotations

import asyncio
import io
import json
import re
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.server.test_view import (
    PROJECT_ROOT,
    _url_decode,
    load_view,
    module_used_server,
    render_request,
)
from tests.server.test_view_vs_render import SIZE, VIEWPORT, _preset_query  # noqa: F401 (VIEWPORT: the browser's size)

PROGRAMS = ("atmosphere_bg", "tile", "compose")
# RMSE bounds in 8-bit steps over all pixels, ~1.5 x measured (Chromium ANGLE/SwiftShader vs Mesa
# llvmpipe, 320 x 180, grossglockner): 0 2.55, 1 1.51, 2 1.67, 3 1.62, 4 4.34 (vertex ids: the
# page's 65 x 65 tiles have no apron), 5 2.65, 100 1.49, 101 2.05, 102 1.20, 103 1.52 (102 and 103
# without SSAO / shadows, as render --url draws a config that leaves them off)
MAX_RMSE = {0: 4.0, 1: 3.0, 2: 3.0, 3: 3.0, 4: 6.5, 5: 4.0, 100: 3.0, 101: 3.5, 102: 2.5, 103: 3.0}
MIN_CHANGE = 8.0          # an overlay's picture against the default one (RMSE)


def _js_constants() -> tuple[dict, dict]:
    text = (PROJECT_ROOT / "server/static/view/urlstate.js").read_text()
    block = text[text.index("export const AXIS_FIELDS = {"):]
    block = block[:block.index("};")]
    fields = dict(re.findall(r"^\s+([A-Z_]+): \[\"(\w+)\"", block, re.MULTILINE))
    constraints = json.loads(re.search(r"^export const CONSTRAINTS = (\{.*\});$", text, re.MULTILINE).group(1))
    return fields, constraints


def test_the_pages_axis_fields_and_constraints_match_the_manifest_and_render_url():
    from shaderkit.renderer.scene.render_url import _SETTING_FIELDS
    from shaderkit.renderer.scene.settings import AXIS_FIELDS, scene_model

    fields, constraints = _js_constants()
    assert set(fields) == {"OVERLAY_MODE", "OVERLAY_POSTSHADING", "NORMAL_MODE", "HEIGHT_LINES", "CURTAIN_MODE"}
    for axis, field in fields.items():   # the config field render --url maps to the axis's setting
        setting = AXIS_FIELDS[axis][0]
        if field == "curtain_settings":
            assert setting == "curtain_mode"
        else:
            assert _SETTING_FIELDS[field][0] == setting, (axis, field)
    model = scene_model()
    expected = {}
    for axis in fields:
        c = model.constraints.get(axis)
        if c is not None:
            expected[axis] = {"default": model.axes[axis].default,
                              "when": {a: sorted(v) for a, v in c.requires}}
    # every constraint on those axes names only those axes (the page sets no other)
    assert all(set(c["when"]) <= set(fields) for c in expected.values()), expected
    assert constraints == expected, (constraints, expected)


# -- in the browser -------------------------------------------------------------------------------


used_server = pytest.fixture(scope="module")(module_used_server)


def _query(config_changes: dict) -> str:
    """The grossglockner camera of test_view_vs_render.py with a config: the original's defaults,
    Phong on (as the page's own default), then the changes."""
    import dataclasses

    from shaderkit.renderer.scene.urlstate import decode_query, default_config, encode_query

    state = decode_query(_preset_query("grossglockner"))
    return encode_query(dataclasses.replace(state, config={**default_config(), "phong_enabled": 1, **config_changes}))


def _render(gl_context, dem: Path, query: str):
    """Pipeline.render of ``render --preset grossglockner --fixed-light --url QUERY``: (image, the
    program hash per program for es300 as the manifest names it, the axis values)."""
    from shaderkit.renderer.render import SceneRequest
    from shaderkit.renderer.scene.settings import scene_model

    frame, settings = render_request(gl_context, SceneRequest(dem=str(dem), preset="grossglockner", size=SIZE,
                                                              fixed_light=True, url=query))
    return frame.image, scene_model().normalize(settings.axis_values())


def _served_hashes(base: str, values: dict) -> dict:
    from shaderkit.bundle import variant_entry, variant_name

    with urllib.request.urlopen(base + "/manifest.json") as resp:
        doc = json.load(resp)
    out = {}
    for name in PROGRAMS:
        entry = doc["programs"][name]
        own = {a: values[a] for a in entry.get("axes", {})}
        found = variant_entry(entry, variant_name(own), "es300")
        assert found is not None, (name, own)
        out[name] = found["program"]
    return out


async def _shot(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(await page.locator("#view").screenshot())).convert("RGB"))


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean()))


async def _drawn(page) -> dict:
    return await page.evaluate("() => ({axes: window.shaderkitView.axes, programs: window.shaderkitView.programs,"
                               " ignored: window.shaderkitView.urlState.ignored, glError: window.shaderkitView.glError})")


async def _settle(page, overlay: int, written: int) -> None:
    """After an overlay key: a ready frame drawn with that overlay, the address bar written since."""
    await page.wait_for_function(
        f"() => (window.shaderkitView.frameAxes || {{}}).OVERLAY_MODE === {overlay}"
        f" && document.body.dataset.state === 'ready' && (window.shaderkitView.urlState.written || 0) > {written}",
        timeout=60_000)
    await asyncio.sleep(0.4)                       # the throttled last URL write


@pytest.mark.asyncio
@pytest.mark.browser
@pytest.mark.slow
async def test_view_draws_the_urls_overlay_as_render_url_does(austria_dem_path, gl_context, used_server,
                                                              browser, tmp_path):
    page = await browser.new_page()
    query = _query({"overlay_mode": 100})
    console = await load_view(page, used_server + "/view?" + query)
    drawn = await _drawn(page)
    reference, values = _render(gl_context, austria_dem_path, query)
    assert values["OVERLAY_MODE"] == 100 and drawn["axes"]["OVERLAY_MODE"] == 100, (values, drawn)
    expected = _served_hashes(used_server, values)
    assert {n: drawn["programs"][n]["hash"] for n in PROGRAMS} == expected, (drawn, expected)
    assert drawn["ignored"] == [] and drawn["glError"] == 0, drawn
    shot = await _shot(page)
    rmse = _rmse(shot, reference)
    default_ref, _ = _render(gl_context, austria_dem_path, _query({}))
    change = _rmse(reference, default_ref)
    print(f"overlay 100 from the URL: RMSE {rmse:.2f} against render --url (the overlay changes the "
          f"picture by {change:.2f})")
    assert change > MIN_CHANGE and rmse <= MAX_RMSE[100], (rmse, change)

    # O through every overlay (settings.py OVERLAYS order) and back to 100: each frame against
    # render --url of the address bar's URL, and the programs against the manifest's variant
    first = shot
    for overlay in (101, 102, 103, 0, 1, 2, 3, 4, 5, 100):
        written = await page.evaluate("() => window.shaderkitView.urlState.written || 0")
        await page.keyboard.press("o")
        await _settle(page, overlay, written)
        url = page.url
        decoded = _url_decode(url)
        assert decoded["config"]["overlay_mode"] == overlay, decoded["config"]
        reference, values = _render(gl_context, austria_dem_path, url.split("?", 1)[1].split("#", 1)[0])
        drawn = await _drawn(page)
        assert {n: drawn["programs"][n]["hash"] for n in PROGRAMS} == _served_hashes(used_server, values), drawn
        before, shot = shot, await _shot(page)
        rmse, change = _rmse(shot, reference), _rmse(shot, before)
        print(f"overlay {overlay} after O: RMSE {rmse:.2f} against render --url of the page's URL, "
              f"{change:.2f} against the picture before")
        assert rmse <= MAX_RMSE[overlay] and change > MIN_CHANGE, (overlay, rmse, change)
    assert _rmse(shot, first) < 0.5                # 100 again: the same picture
    # the config's other fields are as given (the keys changed only overlay_mode)
    given = _url_decode(query)["config"]
    assert {k: v for k, v in decoded["config"].items() if k != "overlay_mode"} == \
        {k: v for k, v in given.items() if k != "overlay_mode"}

    # Shift+O back to 5 and O to 100: programs compiled before are reused (no compile report)
    compiled = await page.evaluate("() => window.shaderkitView.reports.length")
    for key, overlay in (("Shift+O", 5), ("o", 100)):
        written = await page.evaluate("() => window.shaderkitView.urlState.written || 0")
        await page.keyboard.press(key)
        await _settle(page, overlay, written)
    assert await page.evaluate("() => window.shaderkitView.reports.length") == compiled
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()


@pytest.mark.asyncio
@pytest.mark.browser
@pytest.mark.slow
async def test_view_falls_back_where_the_manifest_lists_no_variant(used_server, browser):
    page = await browser.new_page()
    # curtain mode 7: no CURTAIN_MODE value (not in the manifest); the shadow map thumbnails: a
    # pass the page lacks (SSAO and shadows it draws: test_view_effects.py)
    query = _query({"curtain_settings": (7.0, 0.0, 150.0, 0.0), "overlay_shadowmaps_enabled": 1,
                    "overlay_mode": 101})
    console = await load_view(page, used_server + "/view?" + query)
    drawn = await _drawn(page)
    assert drawn["ignored"] == ["overlay_shadowmaps_enabled", "curtain_settings"], drawn
    assert drawn["axes"]["CURTAIN_MODE"] == 1 and drawn["axes"]["OVERLAY_MODE"] == 101, drawn
    assert any("not drawn here" in line and "CURTAIN_MODE=7" in line for line in console), console
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()
