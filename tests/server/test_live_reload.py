"""End to end: a real server on a loopback port, the real watcher, real edits as editors make them."""

from __future__ import annotations

import asyncio
import os

import pytest

from shaderkit.server import keys

from .live_support import (
    manifest_of,
    stage_hash,
    variant_names,
    next_revision,
    save_atomic,
    save_in_place,
    save_vim_backup,
    settled,
    until,
)

pytestmark = pytest.mark.asyncio


async def text_of(http, server, path: str) -> str:
    async with http.get(server.url + path) as resp:
        assert resp.status == 200, path
        return await resp.text()


async def fragment_blob(http, server, doc: dict) -> str:
    return await text_of(http, server, f"/blob/{stage_hash(doc)}")


def revisions(server):
    return list(server.app[keys.store].history.values())


@pytest.mark.parametrize("save", [save_atomic, save_vim_backup, save_in_place])
async def test_a_save_publishes_one_complete_revision(live, project, http, save):
    server = await live()
    new = (project / "lib" / "leaf.glsl").read_text().replace("0.5", "0.75")
    save(project / "lib" / "leaf.glsl", new)
    doc = await next_revision(http, server, 1)
    assert doc["revision"] == 2 and doc["errors"] == []
    assert "return 0.75;" in await fragment_blob(http, server, doc)
    assert await text_of(http, server, "/lib/leaf.glsl") == new
    await settled(server)
    assert [r.number for r in revisions(server)] == [1, 2]       # no torn or extra revision
    assert server.app[keys.store].errors == []                   # the vim dance never broke a build


async def test_chunked_write_with_pauses_is_published_once_complete(live, project, http):
    server = await live(debounce_ms=30)
    body = "".join(f"float f{k}() {{ return {k}.0; }}\n" for k in range(40))
    text = "#pragma once\n// leaf\nfloat leaf() { return 0.5; }\n" + body
    chunks = [text[k:k + len(text) // 4 + 1] for k in range(0, len(text), len(text) // 4 + 1)]
    with open(project / "lib" / "leaf.glsl", "w") as fh:
        for chunk in chunks:                    # pauses longer than the debounce
            fh.write(chunk)
            fh.flush()
            await asyncio.sleep(0.08)
    doc = await next_revision(http, server, 1)
    assert await text_of(http, server, "/lib/leaf.glsl") == text
    await settled(server)
    assert [r.number for r in revisions(server)] == [1, 2]
    assert revisions(server)[-1].snapshot.files["lib/leaf.glsl"] == text.encode()
    assert "float f39()" in await fragment_blob(http, server, doc)


async def test_a_burst_of_saves_is_one_revision(live, project, http):
    server = await live()
    target = project / "main.vert"
    for k in range(20):                          # 20 saves in about 100 ms
        save_atomic(target, f"// save {k}\nvoid main() {{ gl_Position = vec4({k}.0); }}\n")
        await asyncio.sleep(0.005)
    doc = await next_revision(http, server, 1)
    await settled(server)
    assert [r.number for r in revisions(server)] == [1, 2]
    assert doc["revision"] == 2 and "// save 19" in await text_of(http, server, "/main.vert")


async def test_a_save_without_changes_publishes_nothing(live, project, http):
    server = await live()
    reloader = server.app[keys.reloader]
    builds = reloader.builds
    text = (project / "main.frag").read_text()
    save_atomic(project / "main.frag", text)
    save_in_place(project / "other.frag", (project / "other.frag").read_text())
    os.utime(project / "main.vert")
    await until(lambda: reloader.builds > builds, what="a rebuild")
    await settled(server)
    assert (await manifest_of(http, server))["revision"] == 1


async def test_delete_then_recreate(live, project, http):
    server = await live()
    leaf = project / "lib" / "leaf.glsl"
    text = leaf.read_text()
    store, reloader = server.app[keys.store], server.app[keys.reloader]
    builds = reloader.builds
    leaf.unlink()
    await until(lambda: reloader.builds > builds and store.errors, what="the failed build")
    doc = await manifest_of(http, server)
    assert doc["revision"] == 1 and "leaf.glsl" in doc["errors"][0]["message"]
    assert doc["errors"][0]["location"].startswith("main.frag:4")
    assert await text_of(http, server, "/lib/leaf.glsl") == text      # revision 1 is still served
    leaf.write_text(text)                         # the same bytes again: back to revision 1
    await until(lambda: not store.errors, what="recovery")
    await settled(server)
    assert (await manifest_of(http, server))["revision"] == 1
    leaf.unlink()                                 # gone and back within the debounce
    leaf.write_text(text.replace("0.5", "0.25"))
    doc = await next_revision(http, server, 1)
    assert doc["errors"] == [] and "0.25" in await fragment_blob(http, server, doc)


async def test_a_new_file_behind_a_new_include(live, project, http):
    server = await live()
    main = project / "main.frag"
    save_atomic(main, main.read_text().replace('#include "lib/leaf.glsl"\n',
                                               '#include "lib/leaf.glsl"\n#include "fog.glsl"\n'))
    await asyncio.sleep(0.15)                     # the include exists only after the first build
    (project / "fog.glsl").write_text("float fog() { return 1.0; }\n")
    doc = await next_revision(http, server, 1)
    assert "fog.glsl" in doc["files"] and "float fog()" in await fragment_blob(http, server, doc)
    assert doc["errors"] == []


async def test_a_broken_save_keeps_the_last_good_revision(live, project, http):
    server = await live()
    store = server.app[keys.store]
    main = project / "main.frag"
    good = main.read_text()
    save_atomic(main, good.replace("#else\n", "#else\n#if\n"))
    await until(lambda: store.errors, what="the failed build")
    doc = await manifest_of(http, server)
    assert doc["revision"] == 1 and doc["errors"][0]["location"].startswith("main.frag:12")
    assert await text_of(http, server, "/main.frag") == good
    assert "vec4(0.0)" in await fragment_blob(http, server, doc)
    html = await text_of(http, server, "/")
    assert "still served" in html and "main.frag:12" in html
    save_atomic(main, good.replace("vec4(0.0)", "vec4(0.125)"))
    doc = await next_revision(http, server, 1)
    assert doc["revision"] == 2 and doc["errors"] == []
    assert "vec4(0.125)" in await fragment_blob(http, server, doc)
    assert "OK." in await text_of(http, server, "/")


async def test_the_server_survives_a_broken_manifest(live, project, http):
    server = await live()
    store = server.app[keys.store]
    manifest = project / "programs.toml"
    good = manifest.read_text()
    save_atomic(manifest, good + "[programs.broken\n")
    await until(lambda: store.errors, what="the manifest error")
    assert store.errors[0]["path"] == "programs.toml" and store.errors[0]["line"]
    assert (await manifest_of(http, server))["programs"]["main"]
    save_atomic(manifest, good.replace("[axes.FOG]\nvalues = [0, 1]\n", "[axes.FOG]\nvalues = [0, 1]\ndefault = 1\n"))
    doc = await next_revision(http, server, 1)
    assert doc["programs"]["other"]["axes"]["FOG"]["default"] == 1
    assert variant_names(doc, "other") == ["FOG=1"]


async def test_a_restart_mid_session(live, project, http):
    first = await live()
    doc = await manifest_of(http, first)
    epoch, port = doc["epoch"], first.port
    await first.close()
    save_atomic(project / "main.vert", "// while down\nvoid main() { gl_Position = vec4(5.0); }\n")
    second = await live(port=port)             # same address, a new life
    assert second.port == port
    async with http.get(second.url + "/changes",
                        params={"since": doc["revision"], "epoch": epoch, "timeout": "10"}) as resp:
        assert resp.status == 200
        now = await resp.json()
    assert now["epoch"] != epoch and now["revision"] == 1
    assert "// while down" in await text_of(http, second, "/main.vert")
    async with http.get(second.url + "/events", headers={"Last-Event-ID": f"{epoch}-1"}) as resp:
        line = b""
        while not line.startswith(b"id: "):
            line = await asyncio.wait_for(resp.content.readline(), 5)
        assert line.decode().strip() == f"id: {now['epoch']}-1"     # not mistaken for the old 1


async def test_polling_when_inotify_is_unavailable(live, project, http, monkeypatch, caplog):
    from shaderkit.server import watch as server_watch

    def no_inotify():
        raise OSError(28, "inotify watch limit reached")
    monkeypatch.setattr(server_watch, "Observer", no_inotify)
    srv = await live()
    assert "polling" in caplog.text
    save_atomic(project / "main.vert", "void main() { gl_Position = vec4(7.0); }\n")
    doc = await next_revision(http, srv, 1)
    assert doc["revision"] == 2 and "vec4(7.0)" in await text_of(http, srv, "/main.vert")
