"""Static deployment: a ``cli.py build`` bundle served by real nginx, followed by the renderer's
client with ETag/304 polls, fetching only the blobs a rebuild added.

nginx runs as a foreground child on 127.0.0.1 (free ephemeral port) with its config, pid, logs
and temp folders in a private folder, stopped by the test. Without nginx: skipped locally with
the reason, a failure under CI=true (``apt-get install nginx``).
"""

from __future__ import annotations

import asyncio
import os
import time

import aiohttp
import pytest

from shaderkit import cli
from shaderkit.renderer.reload.client import ReloadClient, compile_revision
from shaderkit.server.static_servers import Nginx, StaticServerUnavailable, nginx_path

pytestmark = pytest.mark.asyncio


def _unavailable(reason: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (required when CI=true)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture
def nginx():
    """``nginx(root)`` starts one; every one started is stopped after the test."""
    if nginx_path() is None:
        _unavailable("nginx is not installed (apt-get install nginx)")
    started = []

    def start(root) -> Nginx:
        server = Nginx(str(root))
        started.append(server)
        try:
            return server.start()
        except StaticServerUnavailable as err:
            _unavailable(f"nginx would not start: {err}")

    yield start
    for server in started:
        server.close()


def build(project, dist, age_s: float | None = None) -> None:
    assert cli.main(["build", "--root", str(project), "--out", str(dist), "--variants", "defaults"]) == 0
    if age_s is not None:                     # as if built a while ago: the ETag can be trusted
        then = time.time() - age_s
        for folder, _, names in os.walk(dist):
            for name in names:
                os.utime(os.path.join(folder, name), (then, then))


@pytest.mark.slow
async def test_the_client_follows_a_bundle_on_nginx(project, tmp_path, nginx, gl_context):
    dist = tmp_path / "dist"
    build(project, dist, age_s=60)
    server = nginx(dist)
    client = ReloadClient(server.url, interval=0.02).start()
    try:
        rev = await asyncio.to_thread(client.wait_ready, 5)
        assert rev is not None and client.static and (rev.number, rev.epoch) == (1, "static")
        for h, text in rev.texts.items():
            assert (dist / "blobs" / f"{h}.glsl").read_text() == text
        assert rev.is_matrix                       # build's default: residuals and a variant table
        by_hash, keys = rev.reload_args("gl330")
        assert sorted(k.program for k in keys) == ["main", "other"] and set(keys.values()) == set(by_hash)
        assert all(r.ok for r in compile_revision(rev, gl_context, "gl330"))

        await asyncio.sleep(0.3)
        assert client.stats.manifests == 1 and client.stats.not_modified >= 5   # 304s: nothing new

        fetched = client.stats.blobs
        frag = project / "other.frag"
        frag.write_text(frag.read_text().replace("vec4(0.5)", "vec4(0.7)"))
        build(project, dist)
        rev2 = await asyncio.to_thread(client.wait_ready, 5)
        assert rev2 is not None and rev2.number == 2
        new = set(rev2.texts) - set(rev.texts)
        assert len(new) == 2 and client.stats.blobs - fetched == len(new)     # other.frag, 2 targets

        # A second rebuild in the same second, same manifest size: nginx's ETag (mtime seconds,
        # size) stays the same. The client re-reads a freshly modified manifest unconditionally.
        async with aiohttp.ClientSession() as http:
            async with http.get(server.url + "/manifest.json") as resp:
                etag = resp.headers["ETag"]
            stamp = os.stat(dist / "manifest.json").st_mtime
            frag.write_text(frag.read_text().replace("vec4(0.7)", "vec4(0.9)"))
            build(project, dist)
            os.utime(dist / "manifest.json", (stamp, stamp))
            async with http.get(server.url + "/manifest.json") as resp:
                assert resp.headers["ETag"] == etag
        rev3 = await asyncio.to_thread(client.wait_ready, 5)
        assert rev3 is not None and any("vec4(0.9)" in t for t in rev3.texts.values())

        old = time.time() - 60                    # aged: validators are trusted again
        os.utime(dist / "manifest.json", (old, old))
        await asyncio.sleep(0.2)
        before = client.stats.not_modified
        await asyncio.sleep(0.3)
        assert client.stats.not_modified - before >= 5
        assert client.stats.failures == 0 and client.stats.reports == 0
    finally:
        await asyncio.to_thread(client.stop)


async def test_a_manifest_ahead_of_its_blobs_is_retried_until_complete(project, tmp_path, nginx):
    """A static deploy copying manifest.json before the blobs: no half revision, then the whole one."""
    dist = tmp_path / "dist"
    build(project, dist, age_s=60)
    blob = sorted((dist / "blobs").iterdir())[0]
    held = blob.read_bytes()
    blob.unlink()
    server = nginx(dist)
    client = ReloadClient(server.url, interval=0.02, backoff=(0.02, 0.1)).start()
    try:
        assert await asyncio.to_thread(client.wait_ready, 0.4) is None
        assert client.stats.failures >= 2 and "404" in client.last_error
        blob.write_bytes(held)
        rev = await asyncio.to_thread(client.wait_ready, 5)
        assert rev is not None and rev.number == 1 and blob.stem in rev.texts
    finally:
        await asyncio.to_thread(client.stop)
