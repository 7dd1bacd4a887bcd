"""The renderer's hot-reload client against real loopback servers: complete revisions, only
changed blobs, ETag polls, a frame loop that never waits, backoff across restarts, failures that
keep the last good program and reach /diagnostics mapped, and the original's on-demand mode."""

from __future__ import annotations

import asyncio
import hashlib
import logging
import shutil
import socket
import time

import pytest

from shaderkit.renderer.reload.client import HotReload, ReloadClient, compile_revision
from shaderkit.renderer.reload.ondemand import OnDemandReload
from shaderkit.server import ServerConfig, keys, start_server
from shaderkit.variants import VariantKey, program_hash

from .live_support import rebuild

pytestmark = pytest.mark.asyncio

LEAF = "lib/leaf.glsl"
BROKEN_LEAF = "#pragma once\n// leaf\nfloat leaf() { return undeclared_thing; }\n"


def ready(client: ReloadClient, timeout: float = 5.0):
    """The next complete revision, waited for off the event loop (the server runs on it)."""
    return asyncio.to_thread(client.wait_ready, timeout)


@pytest.fixture
def clients():
    made = []

    def make(*args, **kw):
        client = ReloadClient(*args, **kw).start()
        made.append(client)
        return client

    yield make
    for client in made:
        client.stop()


async def edit(server, project, rel: str, text: str):
    (project / rel).write_text(text)
    rev = await rebuild(server)
    assert rev is not None, "the edit published no revision"
    return rev


async def test_a_revision_is_complete_and_matches_the_server(live, clients):
    server = await live(watch=False, format="texts")     # every variant's texts: program hashes to check
    client = clients(server.url, mode="longpoll")
    rev = await ready(client)
    store = server.app[keys.store]
    assert (rev.number, rev.epoch, client.static) == (1, store.epoch, False)
    served = store.current
    assert rev.number == served.number and set(rev.texts) == set(served.blobs)
    for h, text in rev.texts.items():
        assert hashlib.sha256(text.encode()).hexdigest() == h == served.blobs[h].text_hash
    for target in ("gl330", "es300"):
        by_hash, key_hashes = rev.reload_args(target)
        assert VariantKey.of("main", {"MODE": 0, "FOG": 0}) in key_hashes
        for h, units in by_hash.items():      # rebuilt units hash exactly like the server's
            assert program_hash(units) == h
    unit = rev.unit(rev.manifest["programs"]["main"]["variants"]["FOG=0,MODE=0"]["gl330"]["stages"]["fragment"])
    line = unit.text.split("\n").index("float leaf() { return 0.5; }") + 1
    assert unit.locate(line) == (LEAF, 3)
    assert client.stats.failures == 0 and client.connected


async def test_only_changed_blobs_are_fetched_and_the_newest_revision_wins(live, project, clients):
    server = await live(watch=False)
    client = clients(server.url, mode="longpoll")
    first = await ready(client)
    fetched = client.stats.blobs
    await edit(server, project, "other.frag", (project / "other.frag").read_text().replace("0.5", "0.25"))
    await edit(server, project, "other.frag", (project / "other.frag").read_text().replace("0.25", "0.125"))
    await asyncio.sleep(0.3)                  # both revisions arrive before the frame loop asks
    rev = client.poll_ready()
    assert rev.number == 3 and client.poll_ready() is None
    new = set(rev.texts) - set(first.texts)
    assert new and client.stats.blobs - fetched <= 2 * len(new)   # each edit: its new texts only
    assert client.stats.dropped >= 1 or client.stats.revisions == 2


async def test_polling_revalidates_with_etags(live, project, clients):
    server = await live(watch=False)
    client = clients(server.url, mode="poll", interval=0.02)
    await ready(client)
    await asyncio.sleep(0.3)
    assert client.stats.manifests == 1 and client.stats.not_modified >= 5
    await edit(server, project, "main.vert", "void main() { gl_Position = vec4(1.0); }\n")
    rev = await ready(client)
    assert rev.number == 2 and client.stats.manifests == 2


async def test_the_frame_loop_never_waits_on_the_network(clients):
    """A server that accepts and never answers: poll_ready stays instant, stop is prompt."""
    async def silent(reader, writer):
        await reader.read()                       # hold the connection open, answer nothing
        writer.close()

    stall = await asyncio.start_server(silent, "127.0.0.1", 0)
    port = stall.sockets[0].getsockname()[1]
    try:
        client = clients(f"http://127.0.0.1:{port}", timeout=30)
        await asyncio.sleep(0.1)
        worst = 0.0
        for _ in range(1000):
            start = time.perf_counter()
            assert client.poll_ready() is None
            worst = max(worst, time.perf_counter() - start)
        assert worst < 0.005
        start = time.perf_counter()
        await asyncio.to_thread(client.stop)
        assert time.perf_counter() - start < 2
    finally:
        stall.close()
        await stall.wait_closed()


async def test_the_client_survives_the_server_going_away(project, clients, caplog):
    server = await start_server(ServerConfig(root=str(project), port=0, watch=False))
    port = server.port
    client = clients(server.url, mode="longpoll", backoff=(0.02, 0.2))
    try:
        first = await ready(client)
        with caplog.at_level(logging.WARNING, "shaderkit.renderer.reload"):
            await server.close()
            await asyncio.sleep(0.6)              # several refused retries, backing off
            assert not client.connected and client.stats.failures >= 2
            warned = [r for r in caplog.records if "unreachable" in r.getMessage()]
            assert len(warned) == 1               # logged once, not once per retry
        (project / "main.vert").write_text("void main() { gl_Position = vec4(2.0); }\n")
        server = await start_server(ServerConfig(root=str(project), port=port, watch=False))
        rev = await ready(client)
        assert rev is not None and rev.epoch != first.epoch and client.connected
        assert "vec4(2.0)" in "".join(rev.texts.values())
    finally:
        await server.close()


async def test_a_url_that_is_no_bundle_is_retried_not_fatal(live, clients):
    server = await live(watch=False)
    client = clients(server.url + "/nothing-here", backoff=(0.02, 0.05))
    await asyncio.sleep(0.3)
    assert client.poll_ready() is None and client.stats.failures >= 2
    assert "404" in client.last_error


async def test_compile_revision_maps_errors_and_reports_them(live, project, clients, http, gl_context):
    server = await live(watch=False)
    client = clients(server.url, mode="longpoll", name="python-client")
    rev = await ready(client)
    results = compile_revision(rev, gl_context, "gl330")
    assert {(r.program, r.variant, r.ok) for r in results} == {("main", "FOG=0,MODE=0", True),
                                                              ("other", "FOG=0", True)}
    await edit(server, project, LEAF, BROKEN_LEAF)
    rev = await ready(client)
    failed = [r for r in compile_revision(rev, gl_context, "gl330") if not r.ok]
    assert [r.program for r in failed] == ["main"]
    assert (failed[0].diagnostics[0].path, failed[0].diagnostics[0].line) == (LEAF, 3)
    client.report(rev, failed, ctx=gl_context)
    report = await _report_of(http, server, "python-client", "main")
    assert report["revision"] == rev.number and report["vendor"] == gl_context.info["GL_VENDOR"]
    assert report["diagnostics"][0]["location"].startswith("lib/leaf.glsl:3:")


async def _report_of(http, server, client: str, program: str, timeout: float = 5.0) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        async with http.get(server.url + "/diagnostics") as resp:
            doc = await resp.json()
        for c in doc["clients"]:
            for r in c["reports"] if c["client"] == client else ():
                if r["program"] == program:
                    return r
        assert time.monotonic() < deadline, f"no report from {client} for {program}"
        await asyncio.sleep(0.02)


async def test_hot_reload_keeps_the_last_good_program_and_recovers(live, project, clients, http,
                                                                  gl_context, caplog):
    from shaderkit.renderer.gpu.program_cache import ProgramCache

    server = await live(watch=False)
    client = clients(server.url, mode="longpoll", name="renderer")
    cache = ProgramCache(gl_context, str(project / "programs.toml"), target="gl330", blocks=())
    hot = HotReload(client, cache)
    try:
        handle = cache.get("main")
        good = handle.program_hash
        await ready_for(hot, client)              # revision 1: what the cache has already
        assert handle.program_hash == good
        caplog.set_level(logging.ERROR)
        await edit(server, project, LEAF, BROKEN_LEAF)
        report = await ready_for(hot, client)
        assert VariantKey.of("main", {"MODE": 0, "FOG": 0}) in report.failed
        assert handle.program_hash == good and handle.program is not None   # last good kept
        posted = await _report_of(http, server, "renderer", "main")
        assert not posted["ok"] and posted["diagnostics"][0]["location"].startswith("lib/leaf.glsl:3:")
        await edit(server, project, "main.vert", "void main() { gl_Position = vec4(0.5); }\n")
        await ready_for(hot, client)              # same failure again: not logged again
        logged = [r for r in caplog.records if "undeclared_thing" in r.getMessage()]
        assert len(logged) == 1
        await edit(server, project, LEAF, "#pragma once\n// leaf\nfloat leaf() { return 0.75; }\n")
        report = await ready_for(hot, client)
        assert report.ok and handle.program_hash != good and handle.error is None
        deadline = time.monotonic() + 5
        while not (await _report_of(http, server, "renderer", "main"))["ok"]:
            assert time.monotonic() < deadline, "the recovery was never reported"
            await asyncio.sleep(0.02)
    finally:
        cache.release()


async def test_a_matrix_revision_compiles_and_reloads_the_variants_in_use(live, project, clients, http,
                                                                         gl_context):
    """``serve --variants all``: residual texts and a variant table; the client makes the
    texts of the variants it draws (define lines set), maps errors through the residual."""
    from shaderkit.renderer.gpu.program_cache import ProgramCache

    server = await live(watch=False, variants="all")
    client = clients(server.url, mode="longpoll", name="matrix-renderer")
    rev = await ready(client)
    assert rev.is_matrix and len(rev.texts) == 6        # (main: 2 stages, other: 1) x 2 targets
    results = compile_revision(rev, gl_context, "gl330")
    assert {(r.program, r.variant) for r in results} == {
        ("main", f"FOG={f},MODE={m}") for f in (0, 1) for m in (0, 1, 2)} | {("other", "FOG=0"), ("other", "FOG=1")}
    assert all(r.ok for r in results)
    compiled = [r for r in results if r.seconds > 0]    # variants of one program hash: compiled once
    assert len(compiled) == len({rev.variants("gl330", {(r.program, r.variant)}).__next__()[2]["program"]
                                 for r in results})
    cache = ProgramCache(gl_context, str(project / "programs.toml"), target="gl330", blocks=())
    hot = HotReload(client, cache)
    try:
        handle = cache.get("main", {"MODE": 1})
        good = handle.program_hash
        main = "main.frag"
        await edit(server, project, main, (project / main).read_text().replace("vec4(leaf())", "vec4(leaf() * 2.0)"))
        report = await ready_for(hot, client)
        assert report.ok and handle.program_hash != good and handle.program is not None
        assert set(report.swapped) == {VariantKey.of("main", {"MODE": 1, "FOG": 0})}   # only what is drawn
        await edit(server, project, LEAF, BROKEN_LEAF)
        report = await ready_for(hot, client)
        assert VariantKey.of("main", {"MODE": 1, "FOG": 0}) in report.failed
        deadline = time.monotonic() + 5
        while (posted := await _report_of(http, server, "matrix-renderer", "main"))["ok"]:
            assert time.monotonic() < deadline, "the failure was never reported"
            await asyncio.sleep(0.02)
        assert posted["variant"] == "FOG=0,MODE=1"
        assert posted["diagnostics"][0]["location"].startswith("lib/leaf.glsl:3:")
    finally:
        cache.release()


async def ready_for(hot: HotReload, client: ReloadClient, timeout: float = 5.0):
    """Frame boundaries until one applies a revision (the report)."""
    deadline = time.monotonic() + timeout
    while True:
        report = hot.frame_boundary()
        if report is not None:
            return report
        assert time.monotonic() < deadline, "no revision reached the frame loop"
        await asyncio.sleep(0.005)


# -- on demand: the original's F5 ------------------------------------------------------------
async def test_on_demand_fetches_by_name_with_local_fallback(live, project, tmp_path):
    server = await live(watch=False)
    local = tmp_path / "local"
    shutil.copytree(project, local)
    (local / "only_here.glsl").write_text("// local only\n")
    (project / LEAF).write_text("// served\n")    # the server's snapshot still has the old one
    reloader = OnDemandReload(str(local), server.url, timeout=0.5)
    files = await asyncio.to_thread(reloader.fetch, [LEAF, "only_here.glsl", "gone.glsl"])
    assert files[LEAF].source == "remote" and b"return 0.5" in files[LEAF].data
    assert files["only_here.glsl"].source == "local" and files["only_here.glsl"].error == "HTTP 404"
    assert files["gone.glsl"].source == "missing"


async def test_on_demand_times_out_per_file(project):
    async def silent(reader, writer):
        await reader.read()
        writer.close()

    stall = await asyncio.start_server(silent, "127.0.0.1", 0)
    port = stall.sockets[0].getsockname()[1]
    with socket.socket() as sock:                 # and a port nobody listens on
        sock.bind(("127.0.0.1", 0))
        refused = sock.getsockname()[1]
    try:
        names = ["main.frag", "main.vert", LEAF, "other.frag"]
        start = time.perf_counter()
        files = await asyncio.to_thread(OnDemandReload(str(project), f"http://127.0.0.1:{port}/").fetch, names)
        took = time.perf_counter() - start
        assert 0.45 < took < 1.5                  # 500 ms each, all at once
        assert {f.source for f in files.values()} == {"local"}
        assert files[LEAF].error == "no answer within 500 ms"
        files = await asyncio.to_thread(OnDemandReload(str(project), f"http://127.0.0.1:{refused}/").fetch, names)
        assert {f.source for f in files.values()} == {"local"}
    finally:
        stall.close()
        await stall.wait_closed()


async def test_on_demand_reload_swaps_the_programs_in_use(live, project, tmp_path, gl_context):
    from shaderkit.renderer.gpu.program_cache import ProgramCache

    local = tmp_path / "local"
    shutil.copytree(project, local)
    (project / LEAF).write_text("#pragma once\n// leaf\nfloat leaf() { return 0.25; }\n")
    (project / "main.frag").write_text((project / "main.frag").read_text().replace("vec4(0.0)", "vec4(leaf())"))
    server = await live(watch=False)              # serves the edited copy
    cache = ProgramCache(gl_context, str(local / "programs.toml"), target="gl330", blocks=())
    try:
        handle = cache.get("main")
        before = handle.program_hash
        reloader = OnDemandReload(str(local), server.url)
        names = reloader.loaded_names(cache)
        assert names == ["lib/leaf.glsl", "main.frag", "main.vert"]
        assert reloader.request(names)
        files = None
        deadline = time.monotonic() + 5
        while files is None:                      # the frame loop's view: never blocked
            files = reloader.poll_ready()
            assert time.monotonic() < deadline
            await asyncio.sleep(0.01)
        assert reloader.apply(cache, files) == {}
        report = cache.swap()
        assert report.ok and handle.program_hash != before
        assert "return 0.25" in handle.units["fragment"].text
        assert (local / LEAF).read_text().count("0.5") == 1     # the local copy is untouched
    finally:
        cache.release()
