"""The /live page in real headless Chromium (ANGLE on SwiftShader): every program compiled as
GLSL ES 3.00 in WebGL2, logs posted to /diagnostics and mapped by the server to file:line (the
ANGLE test of the error mapper), recompiled on the next revision over Server-Sent Events.

Needs Debian's ``chromium`` and the ``playwright`` Python package (no ``playwright install``):
skipped with the reason locally, a failure under CI=true.
"""

from __future__ import annotations

import asyncio
import json
import shutil
import time
from pathlib import Path

import pytest

from .live_support import rebuild

pytestmark = pytest.mark.asyncio

LEAF = "lib/leaf.glsl"
BROKEN_LEAF = "#pragma once\n// leaf\nfloat leaf() { return undeclared_thing; }\n"


async def reports_of(http, server, client: str) -> dict:
    async with http.get(server.url + "/diagnostics") as resp:
        doc = await resp.json()
    for c in doc["clients"]:
        if c["client"] == client:
            return c
    return {}


async def wait_page(page, revision: int, state: str, timeout_ms: int = 15000) -> None:
    await page.wait_for_function(
        "([rev, state]) => document.body.dataset.revision === String(rev) && document.body.dataset.state === state",
        arg=[revision, state], timeout=timeout_ms)


@pytest.mark.slow
async def test_live_page_maps_angle_errors_and_follows_revisions(live, project, http, browser):
    (project / LEAF).write_text(BROKEN_LEAF)
    server = await live(watch=False)
    page = await browser.new_page()
    console = []
    page.on("console", lambda msg: console.append(msg.text))
    await page.goto(server.url + "/live?client=chromium-live")
    await wait_page(page, 1, "errors")

    client = await reports_of(http, server, "chromium-live")
    assert "ANGLE" in (client["renderer"] or ""), client["renderer"]
    by_program = {r["program"]: r for r in client["reports"]}
    assert by_program["other"]["ok"] and by_program["other"]["target"] == "es300"
    main = by_program["main"]
    assert not main["ok"] and main["revision"] == 1
    first = main["diagnostics"][0]
    # a real ANGLE log ("ERROR: 0:N: 'undeclared_thing' : undeclared identifier") mapped back
    assert "undeclared_thing" in first["raw"] and first["raw"].startswith("ERROR: 0:")
    assert (first["path"], first["line"], first["stage"]) == (LEAF, 3, "fragment")
    assert first["included_from"] == [{"path": "main.frag", "line": 4}]
    assert first["source_text"] == "float leaf() { return undeclared_thing; }"
    # the test frame: the lone fragment stage drew vec4(0.5) over the canvas
    pixel = await page.get_attribute("tr[data-program=other]", "data-pixel")
    assert all(abs(v - 128) <= 1 for v in json.loads(pixel)), pixel

    (project / LEAF).write_text("#pragma once\n// leaf\nfloat leaf() { return 0.5; }\n")
    assert (await rebuild(server)).number == 2
    await wait_page(page, 2, "ok")            # the revision event made it recompile
    deadline = time.monotonic() + 5
    while True:
        by_program = {r["program"]: r for r in (await reports_of(http, server, "chromium-live"))["reports"]}
        if by_program["main"]["revision"] == 2:
            break
        assert time.monotonic() < deadline
        await asyncio.sleep(0.05)
    assert by_program["main"]["ok"] and by_program["main"]["diagnostics"] == []
    assert not [line for line in console if "error" in line.lower() and "favicon" not in line]
    await page.close()


@pytest.mark.slow
async def test_angle_errors_in_the_projects_own_shaders_map_to_the_include(tmp_path, live, http, browser):
    """REFERENCE 11: GLSL ES has no implicit int -> float (``x > 60``); desktop GL accepts it."""
    root = tmp_path / "project-shaders"
    shutil.copytree(Path(__file__).resolve().parents[2] / "shaders", root)
    encoder = root / "encoder.glsl"
    text = encoder.read_text()
    text += "" if text.endswith("\n") else "\n"
    planted = text.count("\n") + 1
    encoder.write_text(text + "bool shaderkit_planted(highp float x) { return x > 60; }\n")
    # one variant per program: the page reports every variant, the board keeps 32 per client
    server = await live(root=str(root), watch=False, variants="defaults")
    page = await browser.new_page()
    await page.goto(server.url + "/live?client=chromium-project")
    await page.wait_for_function("() => Number(document.body.dataset.revision) === 1", timeout=30000)

    reports = {r["program"]: r for r in (await reports_of(http, server, "chromium-project"))["reports"]}
    including = {name for name, r in reports.items()
                 if any(d.get("path") == "encoder.glsl" for d in r["diagnostics"])}
    assert {"tile", "compose"} <= including, sorted(reports)
    for name in including:
        hit = next(d for d in reports[name]["diagnostics"] if d.get("path") == "encoder.glsl")
        assert hit["line"] == planted and "'>'" in hit["raw"] and hit["raw"].startswith("ERROR: 0:")
        assert hit["source_text"].startswith("bool shaderkit_planted")
    tile = next(d for d in reports["tile"]["diagnostics"] if d.get("path") == "encoder.glsl")
    assert tile["included_from"] == [{"path": "tile.frag", "line": _include_line(root / "tile.frag")}]
    await page.close()


def _include_line(path) -> int:
    lines = path.read_text().split("\n")
    return next(k for k, line in enumerate(lines, 1) if line.strip() == '#include "encoder.glsl"')


async def test_the_live_page_is_served_strictly(client):
    resp = await client.get("/live")
    assert resp.status == 200 and resp.content_type == "text/html"
    assert "connect-src 'self'" in resp.headers["Content-Security-Policy"]
    assert resp.headers["Cache-Control"] == "no-store"
    text = await resp.text()
    assert "webgl2" in text and 'EventSource("events' in text
