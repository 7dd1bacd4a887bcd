"""Fixtures for the server tests: a small shader project, apps, real loopback servers, saves."""

from __future__ import annotations

from pathlib import Path

import aiohttp
import pytest
import pytest_asyncio

from shaderkit.server import ServerConfig, create_app, start_server

from .live_support import SECRET, write_project


@pytest.fixture
def project(tmp_path) -> Path:
    """tmp/shaders (the root) next to tmp/secret.txt, which must never be served."""
    (tmp_path / "secret.txt").write_bytes(SECRET)
    (tmp_path / "secret.glsl").write_bytes(SECRET)
    return write_project(tmp_path / "shaders")


@pytest.fixture
def config(project) -> ServerConfig:
    return ServerConfig(root=str(project), port=0, watch=False)


@pytest_asyncio.fixture
async def client(aiohttp_client, config):
    """The app behind aiohttp's test client; no watcher: tests rebuild with ``rebuild``."""
    return await aiohttp_client(create_app(config))


# -- real servers ------------------------------------------------------------------------------
@pytest_asyncio.fixture
async def live(project):
    """``await live(**config)`` starts a real server on 127.0.0.1, ephemeral port; all are stopped."""
    servers = []

    async def start(**overrides):
        kw = {"root": str(project), "host": "127.0.0.1", "port": 0, **overrides}
        server = await start_server(ServerConfig(**kw))
        servers.append(server)
        return server

    yield start
    for server in servers:
        await server.close()


@pytest_asyncio.fixture
async def http():
    async with aiohttp.ClientSession() as session:
        yield session
