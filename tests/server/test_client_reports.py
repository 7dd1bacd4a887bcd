"""POST /diagnostics: client compile logs mapped back to the sources of their revision."""

from __future__ import annotations

import json

import pytest

from shaderkit.bundle import MATRIX_FORMAT, parse_variant_name, variant_entry
from shaderkit.matrix_bundle import variant_text
from shaderkit.server import ServerConfig, create_app

from .live_support import rebuild

pytestmark = pytest.mark.asyncio

BROKEN_LEAF = "#pragma once\n// leaf\nfloat leaf() { return undeclared_thing; }\n"


async def stage_texts(client, program="main", variant=None, target="es300"):
    """The revision and the stage texts a client compiles for ``variant`` (either format)."""
    doc = await (await client.get("/manifest.json")).json()
    entry = doc["programs"][program]
    if doc["format"] == MATRIX_FORMAT:
        variant = variant or ",".join(f"{a}={entry['axes'][a]['default']}" for a in entry["order"])
        found = variant_entry(entry, variant, target)
        texts = {s: await (await client.get(f"/blob/{h}")).text() for s, h in found["stages"].items()}
        values = parse_variant_name(variant)
        return doc["revision"], {s: variant_text(t, doc["residuals"][found["stages"][s]]["defines"], values)
                                 for s, t in texts.items()}
    variants = entry["variants"]
    stages = variants[variant or next(iter(variants))][target]["stages"]
    return doc["revision"], {s: await (await client.get(f"/blob/{h}")).text() for s, h in stages.items()}


def line_of(text: str, needle: str) -> int:
    return next(k for k, line in enumerate(text.split("\n"), 1) if needle in line)


async def post(client, body, status=200):
    resp = await client.post("/diagnostics", data=body if isinstance(body, (bytes, str)) else json.dumps(body))
    payload = await resp.json()
    assert resp.status == status, payload
    return payload


async def test_angle_log_is_mapped_into_the_include(client):
    rev, texts = await stage_texts(client)
    n = line_of(texts["fragment"], "float leaf()")
    log = f"ERROR: 0:{n}: 'leaf' : redefinition\nERROR: 1 compilation errors.  No code generated.\n"
    report = await post(client, {"client": "phone", "revision": rev, "program": "main", "target": "es300",
                                 "stage": "fragment", "log": log, "vendor": "Google Inc. (ARM)",
                                 "renderer": "ANGLE (ARM, Mali-G78)"})
    first = report["diagnostics"][0]
    assert first["location"] == "lib/leaf.glsl:3:7" and first["stage"] == "fragment"
    assert first["included_from"] == [{"path": "main.frag", "line": 4}]
    assert first["source_text"] == "float leaf() { return 0.5; }"
    assert report["errors"] == 2 and not report["ok"] and report["variant"] == "FOG=0,MODE=0"
    board = await (await client.get("/diagnostics")).json()
    [phone] = board["clients"]
    assert phone["client"] == "phone" and phone["renderer"] == "ANGLE (ARM, Mali-G78)"
    assert phone["reports"][0]["diagnostics"][0]["location"] == "lib/leaf.glsl:3:7"
    html = await (await client.get("/")).text()
    assert "phone" in html and "lib/leaf.glsl:3:7" in html


async def test_the_latest_report_per_client_and_variant_is_kept(client):
    rev, texts = await stage_texts(client)
    n = line_of(texts["fragment"], "float leaf()")
    base = {"client": "tab", "revision": rev, "program": "main", "target": "es300"}
    await post(client, {**base, "logs": {"fragment": f"ERROR: 0:{n}: 'x' : bad\n"}})
    await post(client, {**base, "logs": {"fragment": ""}})                 # compiled fine now
    board = await (await client.get("/diagnostics")).json()
    [tab] = board["clients"]
    assert len(tab["reports"]) == 1 and tab["reports"][0]["ok"] and tab["errors"] == 0


async def test_the_mapping_uses_the_revision_the_client_compiled(client, project):
    rev1, texts1 = await stage_texts(client)
    n = line_of(texts1["fragment"], "float leaf()")
    text = (project / "main.frag").read_text().replace("out vec4 color;", "float a;\nfloat b;\nout vec4 color;")
    (project / "main.frag").write_text(text)
    assert (await rebuild(client)).number == 2
    report = await post(client, {"revision": rev1, "program": "main", "target": "es300",
                                 "stage": "fragment", "log": f"ERROR: 0:{n}: 'leaf' : redefinition\n"})
    assert report["diagnostics"][0]["location"] == "lib/leaf.glsl:3:7"
    rev2, texts2 = await stage_texts(client)
    m = line_of(texts2["fragment"], "out vec4 color")
    report = await post(client, {"revision": rev2, "program": "main", "target": "es300", "stage": "fragment",
                                 "log": f"ERROR: 0:{m}: 'color' : redefinition\n"})
    assert report["diagnostics"][0]["location"].startswith("main.frag:7")


async def test_variants_by_defines(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, variants="all")))
    rev, texts = await stage_texts(client, variant="FOG=0,MODE=2", target="gl330")
    n = line_of(texts["fragment"], "vec4(2.0)")
    report = await post(client, {"revision": rev, "program": "main", "target": "gl330",
                                 "defines": {"MODE": 2}, "logs": {"fragment": f"0:{n}(13): error: oops\n"}})
    assert report["variant"] == "FOG=0,MODE=2" and report["diagnostics"][0]["location"].startswith("main.frag:10")
    # a matrix revision: the residual keeps every branch, so MODE=1's line maps as well
    m = line_of(texts["fragment"], "vec4(leaf())")
    report = await post(client, {"revision": rev, "program": "main", "target": "gl330", "variant": "FOG=1,MODE=1",
                                 "logs": {"fragment": f"0:{m}(13): error: oops\n"}})
    assert report["diagnostics"][0]["location"].startswith("main.frag:8")
    await post(client, {"revision": rev, "program": "main", "target": "gl330", "variant": "FOG=1,MODE=7",
                        "log": "x"}, 400)


@pytest.mark.parametrize("body, status, reason", [
    (b"{not json", 400, "malformed JSON"),
    (b"\xff\xfe", 400, "malformed JSON"),
    ("[1, 2]", 400, "JSON object"),
    ({"revision": 1, "program": "main", "log": "x", "color": 1}, 400, "unknown field"),
    ({"program": "main", "log": "x"}, 400, "'revision'"),
    ({"revision": "1", "program": "main", "log": "x"}, 400, "'revision'"),
    ({"revision": 99, "program": "main", "log": "x"}, 404, "not served"),
    ({"revision": 1, "program": "nope", "log": "x"}, 400, "no program"),
    ({"revision": 1, "program": "main", "target": "gl110", "log": "x"}, 400, "'target'"),
    ({"revision": 1, "program": "main", "target": "es300", "variant": "MODE=7", "log": "x"}, 400, "no variant"),
    ({"revision": 1, "program": "main", "target": "es300", "defines": {"FOO": 1}, "log": "x"}, 400, "no axis"),
    ({"revision": 1, "program": "main", "target": "es300"}, 400, "exactly one of"),
    ({"revision": 1, "program": "main", "target": "es300", "logs": {"geometry": "x"}}, 400, "no stage"),
    ({"revision": 1, "program": "main", "target": "es300", "log": 5}, 400, "'log' must be"),
    ({"client": "<script>", "revision": 1, "program": "main", "target": "es300", "log": ""}, 400, "'client'"),
])
async def test_bad_reports_say_why(client, body, status, reason):
    payload = await post(client, body, status)
    assert reason in payload["error"]


async def test_oversized_bodies_are_413(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, max_body_bytes=1000)))
    resp = await client.post("/diagnostics", data=b"x" * 5000)
    assert resp.status == 413 and "1000 bytes" in (await resp.json())["error"]

    async def chunks():                     # no Content-Length: the read itself is bounded
        for _ in range(10):
            yield b"y" * 500
    resp = await client.post("/diagnostics", data=chunks())
    assert resp.status == 413
    assert (await client.get("/manifest.json")).status == 200


async def test_clients_are_bounded(aiohttp_client, project):
    client = await aiohttp_client(create_app(ServerConfig(root=str(project), watch=False, max_clients=3)))
    for k in range(5):
        await post(client, {"client": f"c{k}", "revision": 1, "program": "other", "target": "gl330", "log": ""})
    board = await (await client.get("/diagnostics")).json()
    assert [c["client"] for c in board["clients"]] == ["c4", "c3", "c2"]


async def test_a_real_mesa_log_round_trip(client, project, gl_context):
    """A client compiles the served blobs on Mesa and posts moderngl's error text as is."""
    import moderngl

    (project / "lib" / "leaf.glsl").write_text(BROKEN_LEAF)
    rev = await rebuild(client)
    _, texts = await stage_texts(client, target="gl330")
    assert gl_context.error == "GL_NO_ERROR"
    with pytest.raises(moderngl.Error) as err:
        gl_context.program(vertex_shader=texts["vertex"], fragment_shader=texts["fragment"])
    assert gl_context.error == "GL_NO_ERROR"
    report = await post(client, {"client": "llvmpipe", "revision": rev.number, "program": "main",
                                 "target": "gl330", "log": str(err.value), "vendor": gl_context.info["GL_VENDOR"],
                                 "renderer": gl_context.info["GL_RENDERER"]})
    first = report["diagnostics"][0]
    column = BROKEN_LEAF.split("\n")[2].index("undeclared_thing") + 1
    assert first["location"] == f"lib/leaf.glsl:3:{column}" and first["stage"] == "fragment"
    assert "undeclared_thing" in first["message"]
