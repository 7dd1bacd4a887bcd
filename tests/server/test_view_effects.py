"""/view's SSAO and shadows (server/static/view/effects.js, ssao.js, shadows.js, cascades.js): the
named sets of shaders/programs.toml drawn from the served es300 variants, against ``Pipeline.render``
of the same URL (Mesa llvmpipe, what ``cli.py render --url URL --ssao SET --shadows SET
--shadow-map-size 1024`` draws), in real headless Chromium (ANGLE on SwiftShader) at 320 x 180 on
the Austria DEM's grossglockner preset, as test_view_vs_render.py.

The page picks a set as ``render`` does: the fragment's #ssao=SET / #shadows=SET as the command
line's --ssao / --shadows, then the URL's config (ssao_enabled, ssao_kernel, csm_enabled) wins.
The shadows use a low sun (date=2024-12-21T15:00, Vienna: 9.5 deg up, long cast shadows; at
16:15 the sun is 0.2 deg up and the frame is almost all shadow, which tells little).

Measured (MEASURED; Chromium 156 ANGLE/SwiftShader vs Mesa llvmpipe, identical over 2 runs): the
RMSE of the page against the renderer with the effect on is 2.26 .. 2.79 (the page without
effects: 2.55). The effect itself, the page's picture with it minus without it against the
renderer's (the rest of the two pipelines' differences cancels out), differs by 0.36 .. 1.85,
where the effect changes the renderer's picture by 6.6 (horizon AO) .. 27 (the original's AO).
Bounds ~1.5 x measured, as the other /view tests; the effect's size must be over 3 x its bound,
so a page that draws no effect, or the wrong one, fails.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import re
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from tests.server.test_view import PROJECT_ROOT, SHADERS, DemServer, load_view, module_used_server
from tests.server.test_view_vs_render import SIZE, VIEWPORT, _preset_query  # noqa: F401 (VIEWPORT: the browser's size)

EFFECTS_JS = PROJECT_ROOT / "server/static/view/effects.js"
LOW_SUN = "2024-12-21T15:00:00"
# case -> (the page's fragment, config changes (None: no config in the URL), the date,
#          render's sets {group: name}, RMSE bound, bound on the effect's difference); measured: MEASURED
CASES = {
    "ssao.horizon": ("ssao=horizon", None, None, {"ssao": "horizon"}, 4.0, 1.1),
    "ssao.original": ("", {"ssao_enabled": 1}, None, {"ssao": "original"}, 4.2, 2.8),
    "ssao.fixed": ("ssao=fixed", {"ssao_enabled": 1}, None, {"ssao": "fixed"}, 3.8, 0.6),
    "shadows.raymarch": ("shadows=raymarch", None, LOW_SUN, {"shadows": "raymarch"}, 3.5, 1.6),
    "shadows.fixed": ("shadows=fixed", None, LOW_SUN, {"shadows": "fixed"}, 3.4, 1.3),
    "shadows.original": ("", {"csm_enabled": 1}, LOW_SUN, {"shadows": "original"}, 3.5, 1.7),
}
SHADOW_MAP = 1024          # texels per cascade side, page (#shadowmap=) and render (SwiftShader is slow)
# (RMSE against render, the effect's size in render's picture, page effect - render effect)
MEASURED = {"ssao.horizon": (2.53, 6.60, 0.70), "ssao.original": (2.79, 27.02, 1.85),
            "ssao.fixed": (2.50, 6.65, 0.36),
            "shadows.raymarch": (2.34, 13.98, 1.02), "shadows.fixed": (2.26, 14.00, 0.86),
            "shadows.original": (2.32, 14.16, 1.15)}


def _js_object(name: str) -> dict:
    """A flat JS object literal of effects.js (``export const NAME = {...};``) as a dict."""
    text = EFFECTS_JS.read_text()
    block = re.search(rf"^export const {name} = (\{{.*?\}});$", text, re.MULTILINE | re.DOTALL).group(1)
    as_json = re.sub(r"([{,]\s*)([A-Za-z_][\w]*)\s*:", r'\1"\2":', block)
    return json.loads(re.sub(r",\s*}", "}", as_json))


def test_the_pages_effect_sets_are_the_manifests():
    from shaderkit.renderer.scene.settings import scene_model

    model = scene_model()
    for group, js in (("ssao", "SSAO_SETS"), ("shadows", "SHADOW_SETS")):
        expected = {s.name: dict(s.values) for s in model.sets.values() if s.group == group}
        assert _js_object(js) == expected, (group, expected)
    runtime = {s.qualified: dict(s.runtime) for s in model.sets.values()
               if s.group in ("ssao", "shadows") and s.runtime}
    assert _js_object("SET_RUNTIME") == runtime, runtime


# -- in the browser -------------------------------------------------------------------------------


used_server = pytest.fixture(scope="module")(module_used_server)   # the sets are served


def _query(config_changes: dict | None, date: str | None) -> str:
    from shaderkit.renderer.scene.urlstate import decode_query, default_config, encode_query

    state = decode_query(_preset_query("grossglockner"))
    if config_changes is not None:
        state = dataclasses.replace(state, config={**default_config(), "phong_enabled": 1, **config_changes})
    if date is not None:
        from datetime import datetime

        state = dataclasses.replace(state, date=datetime.fromisoformat(date))
    return encode_query(state)


def _render(gl_context, dem: Path, query: str, sets: dict):
    """``render --preset grossglockner --url QUERY --ssao/--shadows SET`` (no date in the URL:
    the UBO's fixed light, as the page without one): (image, settings)."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings, set_fields

    fields = {}
    for group, name in sets.items():
        fields.update(set_fields(group, name))
    request = SceneRequest(dem=str(dem), preset="grossglockner", size=SIZE, fixed_light=True, url=query)
    source, _, camera, settings = build_scene(RenderSettings(shadow_map_size=SHADOW_MAP, **fields), request,
                                              log=lambda message: None)
    pipeline = Pipeline(gl_context, source)
    try:
        frame = pipeline.render(camera, settings)
    finally:
        pipeline.release()
    assert gl_context.error == "GL_NO_ERROR"
    return frame.image, settings, frame.stats


async def _shot(page) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(await page.locator("#view").screenshot())).convert("RGB"))


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean()))


def _served(base: str, name: str, values: dict) -> str:
    """The es300 program hash the manifest lists for program ``name`` at these axis values."""
    from shaderkit.bundle import variant_entry, variant_name

    with urllib.request.urlopen(base + "/manifest.json") as resp:
        entry = json.load(resp)["programs"][name]
    found = variant_entry(entry, variant_name({a: values[a] for a in entry.get("axes", {})}), "es300")
    assert found is not None, (name, values)
    return found["program"]


async def _state(page) -> dict:
    return await page.evaluate("() => ({axes: window.shaderkitView.axes, programs: window.shaderkitView.programs,"
                               " ignored: window.shaderkitView.urlState.ignored, glError: window.shaderkitView.glError,"
                               " sets: window.shaderkitView.urlState.effects, effects: window.shaderkitView.effects()})")


async def _load(browser, url: str) -> tuple[dict, np.ndarray]:
    page = await browser.new_page()
    console = await load_view(page, url)
    state = await _state(page)
    shot = await _shot(page)
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console
    await page.close()
    return state, shot


@pytest.mark.asyncio
@pytest.mark.browser
@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
async def test_view_draws_the_effect_set_as_render_does(case, austria_dem_path, gl_context, used_server,
                                                        browser, tmp_path):
    from shaderkit.renderer.scene.settings import scene_model

    fragment, config, date, sets, bound, delta_bound = CASES[case]
    query = _query(config, date)
    page_settings = f"#shadowmap={SHADOW_MAP}" + ("&" + fragment if fragment else "")
    state, shot = await _load(browser, used_server + "/view?" + query + page_settings)
    off_query = _query(None if config is None else {**config, "ssao_enabled": 0, "csm_enabled": 0}, date)
    off_state, off_shot = await _load(browser, used_server + "/view?" + off_query)
    reference, settings, stats = _render(gl_context, austria_dem_path, query, sets)
    plain, _, _ = _render(gl_context, austria_dem_path, off_query, {})

    values = scene_model().normalize(settings.axis_values())
    group, name = case.split(".")
    assert state["sets"][group] == name and state["ignored"] == [] and state["glError"] == 0, state
    for axis in ("SSAO_ENABLED", "SSAO_METHOD", "SSAO_KERNEL_SIZE", "SSAO_RESOLUTION", "SHADOW_RAYMARCH",
                 "CSM_ENABLED", "CSM_FAR_FIX", "CSM_HORIZON_FIX", "CSM_BIAS_FIX"):
        assert state["axes"].get(axis, scene_model().axes[axis].default) == values[axis], (axis, state, values)
    # each pass is the served variant the desktop renderer's settings pick
    programs = {"compose": ("compose", {})}
    if settings.ssao:
        programs.update({"ssao": ("ssao", {}), "ssao_blur_0": ("ssao_blur", {"SSAO_BLUR_DIRECTION": 0}),
                         "ssao_blur_1": ("ssao_blur", {"SSAO_BLUR_DIRECTION": 1})})
        if settings.ssao_half_res:
            programs["ssao_upsample"] = ("ssao_upsample", {})
    cascades = settings.csm and not settings.raymarch_shadows
    if cascades:
        programs["shadowmap"] = ("shadowmap", {})
    for slot, (program, extra) in programs.items():
        assert state["programs"][slot]["hash"] == _served(used_server, program, {**values, **extra}), slot
    if settings.ssao:
        assert state["effects"]["ssao"]["full"] == list(SIZE), state["effects"]
        assert state["effects"]["ssao"]["low"] == ([s // 2 for s in SIZE] if settings.ssao_half_res else None)
    else:
        assert state["effects"]["ssao"] is None and "ssao" not in state["programs"], state
    if settings.raymarch_shadows:
        assert state["effects"]["heightmap"]["size"] == settings.heightmap_size == 1024, state["effects"]
    else:
        assert state["effects"]["heightmap"] is None, state["effects"]
    if cascades:   # the same maps, and as many cascades drawn (shadows.fixed skips empty ones)
        assert state["effects"]["cascades"] == {"size": SHADOW_MAP, "cascades": settings.shadow_cascades,
                                                "drawn": stats.cascades_drawn}, (state["effects"], stats)
    else:
        assert state["effects"]["cascades"] is None and "shadowmap" not in state["programs"], state
    # the page without the effect made none of it
    assert off_state["effects"] == {"settings": {"ssao": None, "heightmapSize": 0, "cascades": None},
                                    "ssao": None, "heightmap": None, "cascades": None}, off_state
    assert set(off_state["programs"]) == {"atmosphere_bg", "tile", "compose"}, off_state["programs"]

    out = Path(os.environ.get("SHADERKIT_VIEW_SHOT_DIR", tmp_path))
    out.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    for label, image in (("view", shot), ("view_off", off_shot), ("render", reference), ("render_off", plain)):
        Image.fromarray(image).save(out / f"{label}_{case}.png")
    # the effect itself: what it changes in the page's picture against what it changes in render's
    # (the rest of the two pipelines' differences cancels out)
    effect_view = shot.astype(np.float64) - off_shot
    effect_render = reference.astype(np.float64) - plain
    rmse = _rmse(shot, reference)
    delta = float(np.sqrt(((effect_view - effect_render) ** 2).mean()))
    size_view, size_render = (float(np.sqrt((e ** 2).mean())) for e in (effect_view, effect_render))
    report = (f"{case}: RMSE {rmse:.2f} against render (bound {bound}); the effect changes the picture by "
              f"{size_view:.2f} in the page, {size_render:.2f} in render, their difference {delta:.2f} "
              f"(bound {delta_bound}); images in {out}")
    print(report)
    assert rmse <= bound, report
    assert delta <= delta_bound and size_render > 3 * delta_bound, report


@pytest.mark.asyncio
@pytest.mark.browser
@pytest.mark.slow
async def test_view_makes_no_effect_pass_while_off_and_lists_what_it_does_not_draw(used_server, browser):
    page = await browser.new_page()
    # the shadow map thumbnails (config overlay_shadowmaps_enabled) are not drawn: listed; the
    # effects off: nothing made
    console = await load_view(page, used_server + "/view?" + _query({"overlay_shadowmaps_enabled": 1}, None))
    state = await _state(page)
    assert state["ignored"] == ["overlay_shadowmaps_enabled"], state
    assert state["effects"]["ssao"] is None and state["effects"]["heightmap"] is None, state
    assert state["effects"]["cascades"] is None, state
    assert set(state["programs"]) == {"atmosphere_bg", "tile", "compose"}, state["programs"]
    assert state["axes"].get("SSAO_ENABLED", 0) == 0 and state["axes"].get("SHADOW_RAYMARCH", 0) == 0, state
    assert any("not drawn here" in line and "overlay_shadowmaps_enabled" in line for line in console), console
    assert not [line for line in console if line.startswith(("error", "pageerror"))], console

    # the page's kernel and noise are the desktop renderer's (renderer/gpu/shadows.py)
    from shaderkit.renderer.gpu.shadows import ssao_kernel, ssao_noise

    tables = await page.evaluate("async () => { const m = await import('./view/ssao.js');"
                                 " return {kernels: Object.fromEntries([8, 16, 32, 64].map((n) =>"
                                 " [n, Array.from(m.ssaoKernel(n))])), noise: Array.from(m.ssaoNoise())}; }")
    for n in (8, 16, 32, 64):
        assert np.array_equal(np.asarray(tables["kernels"][str(n)], np.float32), ssao_kernel(n).reshape(-1)), n
    assert np.array_equal(np.asarray(tables["noise"], np.float32), ssao_noise().reshape(-1))
    await page.close()


@pytest.mark.asyncio
@pytest.mark.browser
@pytest.mark.slow
async def test_view_hot_reloads_an_ssao_pass_alone_and_maps_its_errors(austria_dem_path, browser, tmp_path):
    import shutil

    from tests.server.test_view import _insert_before_end_of_main, _mean_colour, _wait

    root = tmp_path / "shaders"
    shutil.copytree(SHADERS, root, ignore=shutil.ignore_patterns("__pycache__", "*.py"))
    server = DemServer(root, austria_dem_path, tmp_path / "serve.log", variants="used")
    try:
        page = await browser.new_page()
        console = await load_view(page, server.url + "/view?" + _query(None, None) + "#ssao=horizon")
        revision = int(await page.evaluate("() => document.body.dataset.revision"))
        before = await _mean_colour(page)

        # an edit of ssao.frag: only the ssao program is compiled again, and the AO darkens the frame
        _insert_before_end_of_main(root / "ssao.frag", "    out_ssao *= 0.1;   // test: strong AO\n")
        await _wait(page, f"() => Number(document.body.dataset.revision) > {revision}", 10_000, "a new revision")
        await _wait(page, f"() => window.shaderkitView.meanColour()[1] < {before[1] - 8}", 10_000, "the darker AO")
        revision = int(await page.evaluate("() => document.body.dataset.revision"))
        compiled = [r for r in await page.evaluate("() => window.shaderkitView.reports")
                    if r["revision"] == revision and r["kind"] == "compile"]
        assert [r["program"] for r in compiled] == ["ssao"], compiled

        # a broken blur: both directions fail, the error is mapped to ssao_blur.frag, the last good stays
        line = _insert_before_end_of_main(root / "ssao_blur.frag", "    out_ssao *= view_test_undefined_ao;\n")
        await _wait(page, "() => document.body.dataset.state === 'error'", 10_000, "the error overlay")
        text = await page.text_content("#message")
        assert f"ssao_blur.frag:{line}" in text and "view_test_undefined_ao" in text and "last good" in text, text
        posted = await page.evaluate("() => window.shaderkitView.reports")
        assert all(r["status"] == 200 for r in posted), posted   # each pass reported as its manifest program
        assert not [line for line in console if line.startswith(("error", "pageerror"))], console
        await page.close()
    finally:
        server.stop()
