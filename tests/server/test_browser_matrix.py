"""``serve --variants all`` in a real browser: a matrix revision (one residual text per stage, a
variant table) compiled by /live and drawn by /view, each variant's source being its residual with
the define lines set (server/static/view/variants.js)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from .test_browser import reports_of, wait_page
from .test_view import SHADERS, VIEWPORT, check_frame, load_view  # noqa: F401  (VIEWPORT: the browser fixture reads it)

pytestmark = [pytest.mark.asyncio, pytest.mark.browser, pytest.mark.slow]


async def test_live_compiles_one_variant_per_program_of_a_matrix(live, project, http, browser):
    server = await live(watch=False, variants="all")
    page = await browser.new_page()
    console = []
    page.on("console", lambda msg: console.append(msg.text))
    await page.goto(server.url + "/live?client=chromium-matrix")
    await wait_page(page, 1, "ok")
    rows = await page.eval_on_selector_all("#results tr", "rows => rows.map(r => r.cells[1].textContent)")
    async with http.get(server.url + "/manifest.json") as resp:
        doc = await resp.json()
    unique = sum(len(e["targets"]["es300"]["programs"]) for e in doc["programs"].values())
    assert doc["format"] == "shaderkit-matrix-bundle/1" and len(rows) == unique == 5   # main: 3 of 6 (it reads no FOG), other: 2
    assert rows[0] == "FOG=0,MODE=0"                  # the default variant first
    reports = (await reports_of(http, server, "chromium-matrix"))["reports"]
    assert reports and all(r["ok"] for r in reports)
    assert not [line for line in console if "error" in line.lower() and "favicon" not in line]
    await page.close()


async def test_view_draws_the_matrix_of_the_projects_shaders(austria_dem_path, live, browser, tmp_path):
    server = await live(root=str(SHADERS), watch=False, variants="all", dem=str(austria_dem_path))
    page = await browser.new_page()
    console = await load_view(page, server.url + "/view?client=chromium-view-matrix")
    shot = Path(os.environ.get("SHADERKIT_VIEW_SHOT_DIR", tmp_path)) / "view_matrix.png"
    await check_frame(page, console, shot)
    await page.close()
