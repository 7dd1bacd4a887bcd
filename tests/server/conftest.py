"""Fixtures for the server tests: a small shader project, apps, real loopback servers, saves."""

from __future__ import annotations

import importlib.util
import os
import shutil
from pathlib import Path

import aiohttp
import pytest
import pytest_asyncio

from shaderkit.server import ServerConfig, create_app, start_server
from tests.conftest import unavailable

from .live_support import SECRET, write_project

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-gpu-sandbox", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"]


def chromium_path() -> str | None:
    for candidate in (shutil.which("chromium"), "/usr/bin/chromium"):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


@pytest_asyncio.fixture
async def browser(tmp_path, request):
    """A fresh headless Chromium (own user-data-dir), closed after the test; a test module's
    ``VIEWPORT`` sets its size."""
    if importlib.util.find_spec("playwright") is None:
        unavailable("the playwright Python package is not installed (pip install playwright)")
    executable = chromium_path()
    if executable is None:
        unavailable("chromium is not installed (apt-get install chromium)")
    from playwright.async_api import async_playwright

    viewport = getattr(request.module, "VIEWPORT", None)
    size = {"viewport": viewport, "device_scale_factor": 1} if viewport else {}
    async with async_playwright() as pw:
        context = await pw.chromium.launch_persistent_context(
            str(tmp_path / "chromium-profile"), executable_path=executable, headless=True,
            args=CHROMIUM_FLAGS, **size)
        try:
            yield context
        finally:
            await context.close()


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
