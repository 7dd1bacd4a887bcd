"""`render --watch URL`: the renderer keeps running, takes each new revision from a real server
at a frame boundary and rewrites its PNG; a broken edit keeps the last good program."""

from __future__ import annotations

import asyncio
import shutil
import sys
from pathlib import Path

import pytest

from shaderkit.server import ServerConfig, start_server

from .live_support import rebuild

pytestmark = pytest.mark.asyncio
ROOT = Path(__file__).resolve().parents[2]


async def _wait_for(predicate, timeout: float, proc) -> None:
    for _ in range(int(timeout / 0.05)):
        if predicate():
            return
        if proc.returncode is not None:
            break
        await asyncio.sleep(0.05)
    raise AssertionError("timed out waiting for the renderer")


@pytest.mark.slow
async def test_render_watch_rewrites_the_png_on_a_new_revision(tmp_path, gl_context):
    shaders = tmp_path / "shaders"
    shutil.copytree(ROOT / "shaders", shaders)
    server = await start_server(ServerConfig(root=str(shaders), port=0, watch=False))
    out = tmp_path / "watch.png"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, str(ROOT / "cli.py"), "render", "--watch", server.url + "/", "--watch-limit", "1",
        "--size", "64x36", "--out", str(out), cwd=ROOT,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    try:
        await _wait_for(out.exists, 60, proc)
        first = out.read_bytes()
        sky = shaders / "atmosphere_bg.frag"
        text = sky.read_text()
        assert "out_color = vec4(sky, 1.0);" in text
        sky.write_text(text.replace("out_color = vec4(sky, 1.0);", "out_color = vec4(1.0 - sky, 1.0);"))
        assert await rebuild(server) is not None
        _, err = await asyncio.wait_for(proc.communicate(), 60)
    finally:
        if proc.returncode is None:
            proc.kill()
            await proc.wait()
        await server.close()
    assert proc.returncode == 0, err.decode()
    log = err.decode()
    assert "revision 2:" in log and "revision 1:" not in log, log  # only the edit rewrites
    assert out.read_bytes() != first
