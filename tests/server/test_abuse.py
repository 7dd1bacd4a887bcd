"""Issue 14, "shader server under abuse": closed clients, hostile JSON, big reports, cross-site
posts, connection floods, DNS rebinding, and the smaller items (HEAD, includes, #error, limits,
start-up message, publication time).  Every load here is bounded in count and time."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import re
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import aiohttp
import pytest

from shaderkit.server import RunningServer, ServerConfig, create_app, keys

from .live_support import rebuild, until

pytestmark = pytest.mark.asyncio
REPO = Path(__file__).resolve().parents[2]


async def open_raw(host: str, port: int, request: bytes):
    reader, writer = await asyncio.open_connection(host, port)
    writer.write(request)
    await writer.drain()
    return reader, writer


def get(target: str, host: str = "127.0.0.1", extra: str = "") -> bytes:
    return f"GET {target} HTTP/1.1\r\nHost: {host}\r\n{extra}\r\n".encode()


async def close_all(conns) -> None:
    for _, writer in conns:
        writer.close()
    for _, writer in conns:
        try:
            await writer.wait_closed()
        except (ConnectionError, OSError):
            pass


async def status_of(reader, timeout: float = 5.0) -> int:
    line = await asyncio.wait_for(reader.readline(), timeout)
    return int(line.split(b" ", 2)[1])


# -- 1. closed clients free their waiting slots ------------------------------------------------
@pytest.mark.parametrize("path", ["/changes?since=1&timeout=60&client=gone", "/events?client=gone"])
async def test_closed_waiters_free_their_slots_within_a_second(live, http, path):
    server = await live(max_waiters=8, watch=False)
    registry = server.app[keys.connections]
    conns = [await open_raw(server.host, server.port, get(path)) for _ in range(8)]
    await until(lambda: len(registry.open) == 8, 5, "8 waiters")
    async with http.get(server.url + "/changes", params={"since": 1, "timeout": 0.1}) as resp:
        assert resp.status == 503            # every slot is taken while they are connected
    await close_all(conns)
    closed = time.monotonic()
    await until(lambda: not registry.open, 1.0, "the slots of closed clients to be freed")
    assert time.monotonic() - closed < 1.0
    async with http.get(server.url + "/changes", params={"since": 1, "timeout": 0.1}) as resp:
        assert resp.status == 304
    html = await (await http.get(server.url + "/")).text()
    assert "gone" not in html and "None waiting." in html


@pytest.mark.parametrize("path", ["/changes?since=1&timeout=60&client=gone", "/events?client=gone"])
async def test_closed_waiters_are_noticed_without_handler_cancellation(config, path):
    """Any runner (here a plain ``web.AppRunner``, which does not cancel handlers when their
    client goes): the handler watches its connection itself."""
    from aiohttp import web

    app = create_app(ServerConfig(**{**config.__dict__, "max_waiters": 4}))
    runner = web.AppRunner(app, access_log=None, shutdown_timeout=1)
    await runner.setup()
    try:
        site = web.TCPSite(runner, "127.0.0.1", 0)
        await site.start()
        port = runner.addresses[0][1]
        registry = app[keys.connections]
        conns = [await open_raw("127.0.0.1", port, get(path)) for _ in range(4)]
        await until(lambda: len(registry.open) == 4, 5, "4 waiters")
        assert [c["client"] for c in registry.summary()] == ["gone"]
        await close_all(conns)
        await until(lambda: not registry.open, 1.0, "the slots of closed clients to be freed")
        reader, writer = await open_raw("127.0.0.1", port, get("/changes?since=1&timeout=0.1"))
        assert await status_of(reader) == 304
        await close_all([(reader, writer)])
    finally:
        await runner.cleanup()


# -- 2. deeply nested JSON -----------------------------------------------------------------------
@pytest.mark.parametrize("body", [b"[" * 100_000, b'{"a":' * 40_000 + b"1" + b"}" * 40_000,
                                  b'{"client": "x", "logs": ' + b"[" * 60_000 + b"]" * 60_000 + b"}"])
async def test_deeply_nested_json_is_400(client, body, caplog):
    resp = await client.post("/diagnostics", data=body)
    assert resp.status == 400, await resp.text()
    assert "JSON" in (await resp.json())["error"]
    assert "Traceback" not in caplog.text and "Error handling request" not in caplog.text


# -- 3. bounded reports, paged answers ------------------------------------------------------------
def big_log(lines: int, width: int = 200) -> str:
    return "".join(f"ERROR: 0:{1 + k % 9}: 'x{k}' : {'undeclared identifier ' * (width // 22)}\n"
                   for k in range(lines))


async def test_reports_are_bounded_per_client_and_in_all(aiohttp_client, config):
    cfg = ServerConfig(**{**config.__dict__, "max_client_report_bytes": 64 * 1024,
                          "max_report_bytes": 256 * 1024, "max_page_bytes": 100 * 1024})
    client = await aiohttp_client(create_app(cfg))
    board = client.app[keys.diagnostics]
    log = big_log(1100)                       # ~240 KB, 200 diagnostics kept of 1100
    assert 200_000 < len(log) < 250_000
    for k in range(12):
        for program, target in (("main", "es300"), ("main", "gl330"), ("other", "es300")):
            body = {"client": f"phone-{k}", "revision": 1, "program": program, "target": target,
                    "stage": "fragment", "log": log}
            resp = await client.post("/diagnostics", json=body)
            assert resp.status == 200, await resp.text()
            assert board.bytes <= cfg.max_report_bytes
            for c in board.clients.values():
                assert c["bytes"] <= cfg.max_client_report_bytes
    assert board.bytes <= cfg.max_report_bytes and board.dropped > 0
    newest = board.clients["phone-11"]
    assert len(newest["reports"]) >= 1        # the newest report of the newest client is kept
    # paged: every page within the budget (whole clients), all clients reached through ``next``
    seen, offset, pages = [], 0, 0
    while offset is not None:
        resp = await client.get("/diagnostics", params={"offset": offset})
        raw = await resp.read()
        assert resp.status == 200 and len(raw) <= cfg.max_page_bytes + cfg.max_client_report_bytes
        page = json.loads(raw)
        seen += [c["client"] for c in page["clients"]]
        offset, pages = page["next"], pages + 1
        assert pages < 50
    assert seen == list(reversed(board.clients)) and pages > 1
    one = await (await client.get("/diagnostics", params={"client": "phone-11"})).json()
    assert [c["client"] for c in one["clients"]] == ["phone-11"]
    html = await (await client.get("/")).read()
    assert len(html) < 300_000 and b"phone-11" in html


async def test_big_reports_are_mapped_off_the_event_loop(client, monkeypatch):
    import threading

    from shaderkit.server import reports, routes

    threads = []
    real = reports.map_for_revision

    def spy(*args):
        threads.append(threading.current_thread().name)
        return real(*args)

    monkeypatch.setattr(routes, "map_for_revision", spy)
    body = {"client": "c", "revision": 1, "program": "other", "stage": "fragment", "target": "es300",
            "log": big_log(300)}
    assert (await client.post("/diagnostics", json=body)).status == 200
    body["log"] = "ERROR: 0:1: 'x' : small\n"
    assert (await client.post("/diagnostics", json=body)).status == 200
    assert threads[0].startswith("shaderkit-reports") and threads[1] == threading.current_thread().name


# -- 4. cross-site posts -----------------------------------------------------------------------------
REPORT = {"client": "forged", "revision": 1, "program": "other", "target": "es300", "stage": "fragment",
          "log": "ERROR: 0:1: 'x' : bad\n"}


@pytest.mark.parametrize("origin", ["https://evil.example", "null", "http://localhost.evil.example:80",
                                    "http://127.0.0.1.nip.io:5500"])
async def test_cross_site_posts_are_403(client, origin):
    resp = await client.post("/diagnostics", data=json.dumps(REPORT),
                             headers={"Origin": origin, "Content-Type": "text/plain"})
    assert resp.status == 403, await resp.text()
    assert not client.app[keys.diagnostics].clients


@pytest.mark.parametrize("headers", [{}, {"Origin": "http://localhost:8080"}, {"Origin": "http://127.0.0.1:3000"},
                                     {"Origin": "http://[::1]:9000"}])
async def test_posts_without_origin_or_from_loopback_are_taken(client, headers):
    resp = await client.post("/diagnostics", data=json.dumps(REPORT), headers=headers)
    assert resp.status == 200, await resp.text()


async def test_allow_origin_adds_an_origin(aiohttp_client, config):
    from cli import build_parser
    from shaderkit.server.config import DEFAULT_ORIGINS

    args = build_parser().parse_args(["serve", "--allow-origin", "https://app.example", "--allow-host", "dev.box"])
    assert args.allow_origin == ["https://app.example"] and args.allow_host == ["dev.box"]
    client = await aiohttp_client(create_app(ServerConfig(
        **{**config.__dict__, "allowed_origins": DEFAULT_ORIGINS + ("https://app.example",)})))
    assert (await client.post("/diagnostics", json=REPORT, headers={"Origin": "https://app.example"})).status == 200
    assert (await client.post("/diagnostics", json=REPORT, headers={"Origin": "https://b.example"})).status == 403


# -- 5. connection cap, idle and head timeouts ----------------------------------------------------
async def test_connections_over_the_cap_are_refused_and_members_are_served(live, caplog):
    caplog.set_level(logging.INFO)
    server = await live(max_connections=8, watch=False)
    limiter = server.limiter
    assert limiter.cap == 8
    connector = aiohttp.TCPConnector(limit=1)
    async with aiohttp.ClientSession(connector=connector) as member:
        async with member.get(server.url + "/manifest.json") as resp:   # holds one of the 8
            assert resp.status == 200
        flood = []
        for _ in range(40):
            flood.append(await asyncio.open_connection(server.host, server.port))
        await asyncio.sleep(0.2)
        assert limiter.open == 8 and limiter.refused == 33
        refused = 0
        for reader, _ in flood:
            try:
                data = await asyncio.wait_for(reader.read(200), 0.2)
            except TimeoutError:
                continue
            refused += data.startswith(b"HTTP/1.1 503")
        assert refused >= 30
        for _ in range(20):            # the member is served normally during the flood
            start = time.monotonic()
            async with member.get(server.url + "/manifest.json") as resp:
                assert resp.status == 200
            assert time.monotonic() - start < 0.5
        await close_all(flood)
    await until(lambda: limiter.open == 0, 5, "every connection closed")
    text = caplog.text
    assert "Traceback" not in text and text.count("refusing new ones") == 1


async def test_idle_and_slow_head_connections_are_closed(live):
    server = await live(idle_timeout_s=0.5, watch=False)
    idle = await asyncio.open_connection(server.host, server.port)
    slow_reader, slow_writer = await open_raw(server.host, server.port, b"GET /manifest.json HTTP/1.1\r\n")
    start = time.monotonic()

    async def trickle():
        for k in range(20):                 # one header byte pair every 0.1 s: never done
            slow_writer.write(f"X{k}: y\r\n".encode())
            await slow_writer.drain()
            await asyncio.sleep(0.1)

    task = asyncio.create_task(trickle())
    try:
        assert await asyncio.wait_for(idle[0].read(), 3) == b""
        assert await asyncio.wait_for(slow_reader.read(), 3) == b""
        assert time.monotonic() - start < 2.0
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        await close_all([idle, (slow_reader, slow_writer)])


async def test_the_descriptor_limit_is_raised_where_allowed():
    import resource

    from shaderkit.server import raise_fd_limit

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    assert raise_fd_limit() >= soft
    assert resource.getrlimit(resource.RLIMIT_NOFILE)[0] == (hard if hard != resource.RLIM_INFINITY
                                                           else max(soft, 1 << 16))


async def test_the_cap_stays_below_the_descriptor_limit(live, monkeypatch):
    import shaderkit.server as srv

    monkeypatch.setattr(srv, "raise_fd_limit", lambda: 300)
    server = await live(max_connections=100_000, watch=False)
    assert server.limiter.cap == 300 - srv.FD_RESERVE


# -- 6. Host check (DNS rebinding) -------------------------------------------------------------------
async def raw_status(server, host_header: str | None) -> int:
    head = "GET /main.frag HTTP/1.1\r\n" + (f"Host: {host_header}\r\n" if host_header is not None else "")
    reader, writer = await open_raw(server.host, server.port, (head + "Connection: close\r\n\r\n").encode())
    try:
        return await status_of(reader)
    finally:
        await close_all([(reader, writer)])


async def test_foreign_host_names_are_refused_on_loopback(live):
    server = await live(watch=False, allowed_hosts=("dev.box",))
    for host in ("evil.example", f"evil.example:{server.port}", "localhost.evil.example", "127.0.0.1.nip.io",
                 "0.0.0.0", "10.0.0.1", "[fe80::1]:80", "dev.box.evil.example"):
        assert await raw_status(server, host) in (403, 421), host
    for host in ("localhost", f"localhost:{server.port}", "LOCALHOST.", "127.0.0.1", f"127.0.0.2:{server.port}",
                 "[::1]", f"[::1]:{server.port}", "dev.box", f"DEV.box:{server.port}"):
        assert await raw_status(server, host) == 200, host


# -- smaller items -------------------------------------------------------------------------------------
@pytest.mark.parametrize("path", ["/changes", "/events"])
async def test_head_of_waiting_routes_is_405(client, path):
    resp = await client.head(path)
    assert resp.status == 405 and resp.headers["Allow"] == "GET"


async def test_an_include_over_the_size_limit_says_so(aiohttp_client, project):
    (project / "lib" / "leaf.glsl").write_text("#pragma once\nfloat leaf() { return 0.5; }\n" + "//" * 1000 + "\n")
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, max_file_bytes=1000)))
    doc = await (await client.get("/manifest.json")).json()
    [error] = {e["message"] for e in doc["errors"]}
    assert "lib/leaf.glsl" in error and "over the 1000 byte limit" in error, error


async def test_a_tree_over_its_limits_says_edits_are_not_published(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, max_files=5)))
    assert (await (await client.get("/manifest.json")).json())["revision"] == 1
    (project / "extra.glsl").write_text("float extra() { return 1.0; }\n")
    assert await rebuild(client.app) is None
    doc = await (await client.get("/manifest.json")).json()
    assert doc["revision"] == 1
    [error] = doc["errors"]
    assert "more than 5 source files" in error["message"] and "not published" in error["message"]
    html = await (await client.get("/")).text()
    assert "more than 5 source files" in html and "not published" in html


async def test_a_live_error_directive_is_a_build_error(client, project):
    text = (project / "other.frag").read_text().replace("void main() {", "#error other.frag is unfinished\nvoid main() {")
    (project / "other.frag").write_text(text)
    assert await rebuild(client) is None
    doc = await (await client.get("/manifest.json")).json()
    assert doc["revision"] == 1
    error = next(e for e in doc["errors"] if e["program"] == "other")
    assert error["message"] == "#error other.frag is unfinished"
    assert error["location"] == f"other.frag:{text.split(chr(10)).index('#error other.frag is unfinished') + 1}"
    # in a dead branch it is fine
    (project / "other.frag").write_text(text.replace("#error", "#if 0\n#error").replace("unfinished\n", "unfinished\n#endif\n"))
    rev = await rebuild(client)
    assert rev is not None and rev.number == 2


async def test_manifest_says_when_it_was_published(client):
    doc = await (await client.get("/manifest.json")).json()
    published = datetime.fromisoformat(doc["published"].replace("Z", "+00:00"))
    assert doc["published"].endswith("Z") and abs(published.timestamp() - time.time()) < 60


async def test_ipv6_urls_have_brackets():
    server = RunningServer(app=None, runner=None, host="::1", port=18503)
    assert server.url == "http://[::1]:18503"


async def test_serve_logs_the_bound_port_and_stops_cleanly_on_ctrl_c(project):
    await asyncio.to_thread(_serve_and_interrupt, project)


def _serve_and_interrupt(project):
    proc = subprocess.Popen([sys.executable, "cli.py", "serve", "--root", str(project), "--port", "0"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline, lines = time.monotonic() + 20, []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            m = re.search(r"on (http://127\.0\.0\.1:(\d+))/", line)
            if m:
                break
        assert m and m[2] != "0", lines
        import urllib.request

        with urllib.request.urlopen(m[1] + "/manifest.json", timeout=5) as resp:
            assert json.load(resp)["revision"] >= 1
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode in (0, 130) and "Traceback" not in out, out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
