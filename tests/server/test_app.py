"""The application's life: start-up errors, clean shut-down with clients still waiting."""

from __future__ import annotations

import asyncio
import socket
import time

import aiohttp
import jinja2
import pytest

from shaderkit.server import (
    ServerConfig,
    ServerConfigError,
    ServerError,
    create_app,
    keys,
    start_server,
    templates,
)

pytestmark = pytest.mark.asyncio


async def test_a_missing_root_is_a_config_error(tmp_path):
    with pytest.raises(ServerConfigError, match="not a folder"):
        create_app(ServerConfig(root=str(tmp_path / "nope")))


async def test_a_taken_port_is_a_server_error(project):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        with pytest.raises(ServerError, match="cannot listen"):
            await start_server(ServerConfig(root=str(project), port=sock.getsockname()[1]))


async def test_defaults():
    config = ServerConfig()
    assert (config.host, config.port, config.root, config.debounce_ms) == ("127.0.0.1", 5500, "shaders", 30)
    assert config.loopback_only and not ServerConfig(host="0.0.0.0").loopback_only


async def test_templates_are_strict():
    env = templates()
    assert env.undefined is jinja2.StrictUndefined and env.autoescape
    with pytest.raises(jinja2.UndefinedError):
        env.get_template("status.html.j2").render()


async def test_shutdown_ends_waiting_clients(project):
    server = await start_server(ServerConfig(root=str(project), port=0))
    async with aiohttp.ClientSession() as http:
        poll = asyncio.ensure_future(http.get(server.url + "/changes", params={"since": "1", "timeout": "30"}))
        stream = await http.get(server.url + "/events")
        await asyncio.sleep(0.1)
        assert len(server.app[keys.connections].open) == 2
        start = time.perf_counter()
        await server.close()
        assert time.perf_counter() - start < 3
        resp = await asyncio.wait_for(poll, 3)
        assert resp.status == 503
        resp.release()
        stream.close()
