"""The HTTP interface through aiohttp's test client (no watcher: builds are triggered)."""

from __future__ import annotations

import asyncio
import json

import pytest

from shaderkit.server import ServerConfig, create_app, keys

from .live_support import rebuild, stage_hash

pytestmark = pytest.mark.asyncio


async def get_json(client, path, status=200, **kw):
    resp = await client.get(path, **kw)
    assert resp.status == status, await resp.text()
    return await resp.json(), resp


async def test_manifest_shape_and_etag(client):
    doc, resp = await get_json(client, "/manifest.json")
    assert doc["revision"] == 1 and doc["errors"] == [] and doc["format"] == "shaderkit-matrix-bundle/1"
    assert sorted(doc["programs"]) == ["main", "other"]
    at = doc["programs"]["main"]["targets"]["es300"]
    assert set(at) == {"stages", "programs", "variants"} and set(at["stages"]) == {"vertex", "fragment"}
    assert list(at["variants"]) == ["00"] and set(doc["residuals"]) >= set(at["stages"].values())
    assert doc["files"]["lib/leaf.glsl"]
    etag = resp.headers["ETag"]
    assert resp.headers["X-Shaderkit-Revision"] == "1" and resp.headers["Cache-Control"] == "no-cache"
    again = await client.get("/manifest.json", headers={"If-None-Match": etag})
    assert again.status == 304 and again.headers["ETag"] == etag and await again.read() == b""
    weak = await client.get("/manifest.json", headers={"If-None-Match": f'"x", W/{etag}'})
    assert weak.status == 304
    other = await client.get("/manifest.json", headers={"If-None-Match": '"stale"'})
    assert other.status == 200


async def test_the_texts_format_lists_every_variants_texts(aiohttp_client, config):
    from dataclasses import replace

    client = await aiohttp_client(create_app(replace(config, format="texts")))
    doc, _ = await get_json(client, "/manifest.json")
    assert doc["format"] == "shaderkit-bundle/1"
    entry = doc["programs"]["main"]["variants"]["FOG=0,MODE=0"]["es300"]
    assert set(entry) == {"program", "stages"} and set(entry["stages"]) == {"vertex", "fragment"}


async def test_blobs_are_immutable_texts(client):
    doc, _ = await get_json(client, "/manifest.json")
    digest = stage_hash(doc)
    resp = await client.get(f"/blob/{digest}")
    text = await resp.text()
    assert resp.status == 200 and text.startswith("#version 300 es\n") and "float leaf()" in text
    assert "immutable" in resp.headers["Cache-Control"] and resp.headers["ETag"] == f'"{digest}"'
    assert (await client.get(f"/blob/{digest}", headers={"If-None-Match": f'"{digest}"'})).status == 304
    origin, _ = await get_json(client, f"/origin/{digest}")
    assert "lib/leaf.glsl" in origin["files"] and origin["target"] == "es300"
    assert (await client.get("/blob/" + "0" * 64)).status == 404
    assert (await client.get("/blob/not-a-hash")).status == 404


async def test_flat_and_prefixed_files_with_etag(client, project):
    flat = await client.get("/main.frag")
    assert flat.status == 200 and await flat.text() == (project / "main.frag").read_text()
    assert flat.headers["Content-Type"].startswith("text/plain")
    nested = await client.get("/shaders/lib/leaf.glsl")
    assert await nested.text() == (project / "lib" / "leaf.glsl").read_text()
    assert (await client.get("/lib/leaf.glsl")).status == 200
    etag = nested.headers["ETag"]
    assert (await client.get("/shaders/lib/leaf.glsl", headers={"If-None-Match": etag})).status == 304
    assert (await client.get("/nothing.frag")).status == 404
    head = await client.head("/main.frag")
    assert head.status == 200 and head.headers["ETag"] == flat.headers["ETag"]


async def test_files_of_an_older_revision(client, project):
    (project / "main.vert").write_text("// v2\nvoid main() { gl_Position = vec4(1.0); }\n")
    rev = await rebuild(client)
    assert rev.number == 2
    old = await client.get("/main.vert", params={"rev": "1"})
    assert "vec4(0.0)" in await old.text() and old.headers["X-Shaderkit-Revision"] == "1"
    assert "// v2" in await (await client.get("/main.vert")).text()
    assert (await client.get("/main.vert", params={"rev": "7"})).status == 404
    assert (await client.get("/main.vert", params={"rev": "x"})).status == 400


async def test_old_revisions_are_gone(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, keep_revisions=2)))
    for k in range(3):
        (project / "main.vert").write_text(f"// {k}\nvoid main() {{ gl_Position = vec4(0.0); }}\n")
        await rebuild(client)
    assert client.app[keys.store].current.number == 4
    assert (await client.get("/main.vert", params={"rev": "1"})).status == 410


async def test_no_op_build_publishes_nothing(client, project):
    (project / "main.frag").write_text((project / "main.frag").read_text())   # same bytes
    assert await rebuild(client) is None
    doc, _ = await get_json(client, "/manifest.json")
    assert doc["revision"] == 1


async def test_long_poll(client, project):
    doc, _ = await get_json(client, "/changes", params={"since": "0"})   # already newer: at once
    assert doc["revision"] == 1
    resp = await client.get("/changes", params={"since": "1", "timeout": "0.05"})
    assert resp.status == 304
    waiting = asyncio.ensure_future(client.get("/changes", params={"since": "1", "timeout": "10"}))
    await asyncio.sleep(0.05)
    assert not waiting.done()
    (project / "other.frag").write_text((project / "other.frag").read_text() + "// new\n")
    await rebuild(client)
    resp = await asyncio.wait_for(waiting, 5)
    assert resp.status == 200 and (await resp.json())["revision"] == 2


async def test_long_poll_from_another_server_life_answers_at_once(client):
    epoch = client.app[keys.store].epoch
    doc, _ = await get_json(client, "/changes", params={"since": "1", "epoch": "0ld", "timeout": "10"})
    assert doc["revision"] == 1 and doc["epoch"] == epoch
    doc, _ = await get_json(client, "/changes", params={"since": "9", "timeout": "10"})   # ahead of us
    assert doc["revision"] == 1


@pytest.mark.parametrize("query", [{"since": "-1"}, {"since": "x"}, {"since": "1", "timeout": "nan"},
                                   {"since": "1", "timeout": "-3"}, {"since": "1", "timeout": "soon"}])
async def test_long_poll_bad_arguments(client, query):
    body, _ = await get_json(client, "/changes", status=400, params=query)
    assert body["error"]


async def test_long_poll_timeout_is_capped(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False,
                                                          max_longpoll_s=0.1, default_longpoll_s=0.1)))
    resp = await asyncio.wait_for(client.get("/changes", params={"since": "1", "timeout": "3600"}), 5)
    assert resp.status == 304


async def test_waiters_are_bounded(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, max_waiters=2)))
    held = [asyncio.ensure_future(client.get("/changes", params={"since": "1", "timeout": "0.5"}))
            for _ in range(2)]
    await asyncio.sleep(0.1)
    refused = await client.get("/changes", params={"since": "1", "timeout": "2"})
    assert refused.status == 503 and refused.headers["Retry-After"]
    assert (await client.get("/events")).status == 503
    assert (await client.get("/manifest.json")).status == 200     # the rest is not affected
    for task in held:
        (await task).release()


async def read_event(resp) -> tuple[str, dict, str | None]:
    """The next SSE event (comments skipped)."""
    event, data, ident = "message", "", None
    while True:
        line = (await asyncio.wait_for(resp.content.readline(), 5)).decode()
        if line == "\n":
            if data:
                return event, json.loads(data), ident
            continue
        field, _, value = line.rstrip("\n").partition(": ")
        if field == "event":
            event = value
        elif field == "data":
            data += value
        elif field == "id":
            ident = value


async def test_server_sent_events(client, project):
    resp = await client.get("/events")
    assert resp.status == 200 and resp.headers["Content-Type"].startswith("text/event-stream")
    event, data, ident = await read_event(resp)
    epoch = client.app[keys.store].epoch
    assert event == "revision" and data["revision"] == 1 and ident == f"{epoch}-1"
    (project / "main.frag").write_text('#include "missing.glsl"\nvoid main() {}\n')
    await rebuild(client)
    event, data, _ = await read_event(resp)
    assert event == "errors" and data["revision"] == 1 and "missing.glsl" in data["errors"][0]["message"]
    (project / "main.frag").write_text("void main() {}\n")
    await rebuild(client)
    event, data, ident = await read_event(resp)
    assert event == "revision" and data["revision"] == 2 and ident == f"{epoch}-2"
    event, data, _ = await read_event(resp)
    assert event == "errors" and data["errors"] == []
    resp.close()


async def test_events_resume_after_last_event_id(client, project):
    epoch = client.app[keys.store].epoch
    resp = await client.get("/events", headers={"Last-Event-ID": f"{epoch}-1"})
    (project / "main.vert").write_text("void main() { gl_Position = vec4(2.0); }\n")
    await rebuild(client)
    event, data, _ = await read_event(resp)
    assert event == "revision" and data["revision"] == 2      # revision 1 was not sent again
    resp.close()


async def test_status_page(client, project):
    resp = await client.get("/")
    html = await resp.text()
    assert resp.status == 200 and resp.headers["Content-Type"].startswith("text/html")
    assert "revision 1" in html and "main.frag" in html and "OK." in html
    (project / "lib" / "leaf.glsl").write_text('#pragma once\n#include "<script>x.glsl"\n')
    await rebuild(client)
    html = await (await client.get("/")).text()
    assert "still served" in html and "lib/leaf.glsl:2" in html and "included from main.frag:4" in html
    assert "<script>x.glsl" not in html and "&lt;script&gt;x.glsl" in html       # escaped


async def test_unknown_methods_are_405(client):
    for method, path in [("PUT", "/manifest.json"), ("DELETE", "/main.frag"), ("POST", "/blob/x"),
                         ("PATCH", "/diagnostics"), ("TRACE", "/"), ("POST", "/changes")]:
        resp = await client.request(method, path)
        assert resp.status == 405, (method, path)
        assert (await resp.json())["status"] == 405


async def test_cors(client):
    allowed = {"Origin": "http://localhost:8080"}
    resp = await client.get("/manifest.json", headers=allowed)
    assert resp.headers["Access-Control-Allow-Origin"] == "http://localhost:8080"
    assert "ETag" in resp.headers["Access-Control-Expose-Headers"]
    resp = await client.get("/manifest.json", headers={"Origin": "http://localhost.evil.example:8080"})
    assert "Access-Control-Allow-Origin" not in resp.headers
    resp = await client.get("/manifest.json", headers={"Origin": "https://evil.example"})
    assert "Access-Control-Allow-Origin" not in resp.headers
    pre = await client.options("/manifest.json", headers={
        **allowed, "Access-Control-Request-Method": "GET", "Access-Control-Request-Headers": "if-none-match",
        "Access-Control-Request-Private-Network": "true"})
    assert pre.status == 204 and "If-None-Match" in pre.headers["Access-Control-Allow-Headers"]
    assert pre.headers["Access-Control-Allow-Private-Network"] == "true"
    assert pre.headers["Access-Control-Allow-Origin"] == "http://localhost:8080"
    pre = await client.options("/manifest.json", headers={
        "Origin": "https://evil.example", "Access-Control-Request-Method": "GET"})
    assert pre.status == 403
    pre = await client.options("/main.frag", headers={**allowed, "Access-Control-Request-Method": "DELETE"})
    assert pre.status == 405


async def test_cors_origins_are_configurable(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(
        root=str(project), watch=False, allowed_origins=("https://maps.example",))))
    ok = await client.get("/main.frag", headers={"Origin": "https://maps.example"})
    assert ok.headers["Access-Control-Allow-Origin"] == "https://maps.example"
    no = await client.get("/main.frag", headers={"Origin": "http://localhost:8080"})
    assert "Access-Control-Allow-Origin" not in no.headers
