"""Hostile input on a real loopback server: raw request lines (no client-side normalising)."""

from __future__ import annotations

import asyncio
import os
import time

import aiohttp
import pytest

from .live_support import SECRET, next_revision

pytestmark = pytest.mark.asyncio


async def raw_request(server, target: str, method: str = "GET", extra: bytes = b"") -> tuple[int, bytes]:
    """Send ``target`` byte for byte; (status, whole response)."""
    reader, writer = await asyncio.open_connection(server.host, server.port)
    try:
        request = f"{method} ".encode() + target.encode("latin-1", "surrogateescape") + \
            b" HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n" + extra + b"\r\n"
        writer.write(request)
        await writer.drain()
        data = await asyncio.wait_for(reader.read(), 10)
    finally:
        writer.close()
        await writer.wait_closed()
    return int(data.split(b" ", 2)[1]), data


def traversals(project) -> list[str]:
    outside = str(project.parent / "secret.txt")
    paths = []
    for prefix in ("/", "/shaders/", "/blob/", "/origin/", "/shaders/lib/"):
        paths += [prefix + p for p in (
            "../secret.txt", "../../secret.txt", "..%2fsecret.txt", "%2e%2e/secret.txt",
            "%2E%2E%2Fsecret.txt", ".%2e/secret.txt", "%2e%2e%2f%2e%2e%2fsecret.txt",
            "%252e%252e%252fsecret.txt", "..%252fsecret.txt", "%25%32%65%25%32%65/secret.txt",
            "..\\secret.txt", "..%5csecret.txt", "%5c..%5csecret.txt", "..%c0%afsecret.txt",
            "%c0%ae%c0%ae/secret.txt", "..;/secret.txt", "./../secret.txt", "lib/../../secret.glsl",
            "leak.glsl", "up/secret.txt", "up/shaders/main.frag", "main.frag%00", "main.frag%00.txt",
            "%00../secret.txt", outside.lstrip("/"), "%2f" + outside.lstrip("/").replace("/", "%2f"),
            "C:/secret.txt", "C:%5csecret.txt", "/" + outside.lstrip("/"), ".%00./secret.txt")]
    paths += ["//" + outside.lstrip("/"), outside, "/shaders/" + outside, "/shaders/%2F" + outside.lstrip("/"),
              "/..", "/shaders/..", "/shaders/.", "/%2e%2e", "/.hidden.glsl", "/shaders/.hidden.glsl"]
    return paths


@pytest.fixture
def hostile_project(project):
    os.symlink(project.parent / "secret.glsl", project / "leak.glsl")
    os.symlink(project.parent, project / "up")
    (project / ".hidden.glsl").write_text("hidden")
    return project


async def test_path_traversal_never_leaks(live, hostile_project):
    server = await live()
    for target in traversals(hostile_project):
        status, data = await raw_request(server, target)
        assert status in (403, 404), (target, data[:200])
        assert SECRET not in data and b"hidden" not in data.split(b"\r\n\r\n", 1)[-1], target
    status, data = await raw_request(server, "/main.frag")
    assert status == 200 and b"void main()" in data


async def test_malformed_request_lines_are_refused(live, hostile_project):
    server = await live()
    for target in ("/main.frag\x00", "/\x00../secret.txt", "/shaders/../\x00secret.txt", "../secret.txt",
                   "/shaders/..\\..\\secret.txt"):
        status, data = await raw_request(server, target)
        assert status in (400, 403, 404), (target, data[:200])
        assert SECRET not in data


async def test_a_symlink_made_while_serving_is_not_followed_out(live, project, http):
    server = await live()
    rev = 1
    os.symlink(project.parent / "secret.glsl", project / "sneaky.glsl")
    (project / "other.frag").write_text((project / "other.frag").read_text() + "// touch\n")
    doc = await next_revision(http, server, rev)
    assert "sneaky.glsl" not in doc["files"]
    status, data = await raw_request(server, "/sneaky.glsl")
    assert status == 404 and SECRET not in data


async def test_unknown_methods(live):
    server = await live()
    for method in ("PUT", "DELETE", "PATCH", "TRACE", "PROPFIND", "OPTIONS"):
        status, data = await raw_request(server, "/manifest.json", method)
        assert status == 405 and b"Allow: GET,HEAD" in data, method
    # a token the HTTP parser does not know is refused before routing
    status, _ = await raw_request(server, "/manifest.json", "BREW")
    assert status in (400, 405, 501)


async def test_idle_waiters_and_slow_clients_do_not_stall_others(live, project):
    server = await live(max_waiters=200, write_timeout_s=1.0)
    async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as http:
        await _many_idle_clients(server, project, http)


async def _many_idle_clients(server, project, http):
    url = server.url
    polls = [asyncio.ensure_future(http.get(url + "/changes", params={"since": "1", "timeout": "30"}))
             for _ in range(60)]
    streams = [await http.get(url + "/events") for _ in range(60)]
    # a slow-loris: a request line and half a header, never finished
    _, loris = await asyncio.open_connection(server.host, server.port)
    loris.write(b"GET /manifest.json HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
    # a client that starts an event stream and never reads it
    _, mute = await asyncio.open_connection(server.host, server.port)
    mute.write(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    await asyncio.sleep(0.2)
    start = time.perf_counter()
    for path in ("/manifest.json", "/main.frag", "/", "/diagnostics"):
        async with http.get(url + path) as resp:
            assert resp.status == 200
    assert time.perf_counter() - start < 2.0
    (project / "main.vert").write_text("void main() { gl_Position = vec4(3.0); }\n")
    answered = await asyncio.wait_for(asyncio.gather(*polls), 10)
    assert {r.status for r in answered} == {200}
    for resp in answered:
        assert (await resp.json())["revision"] == 2
        resp.release()
    for resp in streams:
        resp.close()
    for writer in (loris, mute):
        writer.close()
        await writer.wait_closed()
