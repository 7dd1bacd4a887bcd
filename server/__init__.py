"""server: the hot-reload server (``python cli.py serve``).

::

    editor saves --watchdog thread--> Reloader (debounce) --worker thread-->
        read_snapshot (every file once, settled) -> SnapshotBuilder (shaderkit, in memory)
        --event loop--> RevisionStore: revision N+1 (immutable), or errors beside revision N
            |
            +-- GET /manifest.json  /blob/<hash>  /origin/<hash>  /<name>  /shaders/<path>
            +-- GET /changes?since=N (long-poll)   GET /events (SSE)
            +-- POST /diagnostics (client compile logs -> mapped)   GET /diagnostics   GET /

The server compiles nothing: it serves texts, clients compile them and post their logs.
``create_app(config)`` builds the aiohttp application; ``run(config)`` serves it until
Ctrl+C; ``start_server(config)`` runs it inside an existing event loop (tests, tools).
"""

from __future__ import annotations

import asyncio
import logging
import os
import sys
from dataclasses import dataclass

import jinja2
from aiohttp import web

from . import keys
from .clients import ConnectionRegistry
from .config import ServerConfig, ServerConfigError, ServerError
from .http import add_headers, cors_preflight, json_errors
from .reload import Reloader
from .reports import DiagnosticsBoard
from .revisions import RevisionStore
from .routes import setup_routes
from .watch import TreeWatcher

__all__ = ["ServerConfig", "ServerError", "ServerConfigError", "create_app", "run", "start_server", "templates",
           "RunningServer"]

log = logging.getLogger("shaderkit.server")
TEMPLATES = os.path.join(os.path.dirname(__file__), "templates")


def templates() -> jinja2.Environment:
    """The one template environment: a missing variable is an error, every value is escaped."""
    return jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)


def create_app(config: ServerConfig) -> web.Application:
    if not os.path.isdir(config.root):
        raise ServerConfigError(f"shader root {config.root} is not a folder")
    app = web.Application(client_max_size=config.max_body_bytes,
                          middlewares=[json_errors, cors_preflight])
    store = RevisionStore(os.path.realpath(config.root), config.keep_revisions)
    app[keys.config] = config
    app[keys.store] = store
    app[keys.reloader] = Reloader(config, store)
    app[keys.connections] = ConnectionRegistry(config.max_waiters)
    app[keys.diagnostics] = DiagnosticsBoard(config.max_clients, config.max_reports_per_client)
    app[keys.templates] = templates()
    setup_routes(app)
    app.on_response_prepare.append(add_headers)
    app.on_shutdown.append(_wake_waiters)
    app.cleanup_ctx.append(_watch_and_build)
    return app


async def _watch_and_build(app: web.Application):
    """Start-up: watcher first (no edit slips between it and the first build), then build."""
    config, reloader = app[keys.config], app[keys.reloader]
    reloader.start()
    watcher = TreeWatcher(config.root, config.extensions) if config.watch else None
    try:
        if watcher is not None:
            reloader.track_writers = watcher.reports_close
            watcher.start(asyncio.get_running_loop(), reloader.notify)
        await reloader.rebuild_now()
        yield
    finally:
        if watcher is not None:
            await asyncio.to_thread(watcher.stop)
        await reloader.stop()


async def _wake_waiters(app: web.Application) -> None:
    app[keys.store].close()     # long-polls and event streams end instead of holding shut-down


@dataclass
class RunningServer:
    app: web.Application
    runner: web.AppRunner
    host: str
    port: int

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    async def close(self) -> None:
        """Stop listening, end waiters, stop the watcher and the builds (idempotent)."""
        if self.runner.server is not None:
            await self.runner.cleanup()


async def start_server(config: ServerConfig) -> RunningServer:
    """Serve ``config`` in the running loop (port 0: an ephemeral one); ``await s.close()``."""
    app = create_app(config)
    runner = web.AppRunner(app, access_log=None, shutdown_timeout=5)
    await runner.setup()
    try:
        site = web.TCPSite(runner, config.host, config.port)
        await site.start()
    except OSError as err:
        await runner.cleanup()
        raise ServerError(f"cannot listen on {config.host}:{config.port}: {err.strerror}") from None
    port = runner.addresses[0][1]
    return RunningServer(app, runner, config.host, port)


def run(config: ServerConfig) -> int:
    """Serve until interrupted (the ``serve`` command); returns the exit code."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="shaderkit: %(message)s", stream=sys.stderr)
    if not config.loopback_only:
        log.warning("listening on %s: the shader sources are readable from the network", config.host)
    app = create_app(config)
    url = f"http://{config.host}:{config.port}/"
    try:
        web.run_app(app, host=config.host, port=config.port, access_log=None, shutdown_timeout=5,
                    print=lambda _: log.info("serving %s on %s (Ctrl+C to stop)", config.root, url))
    except OSError as err:
        raise ServerError(f"cannot listen on {config.host}:{config.port}: {err.strerror}") from None
    return 0
