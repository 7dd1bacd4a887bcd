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
import signal
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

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
           "raise_fd_limit", "ConnectionLimiter",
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
    app[keys.diagnostics] = DiagnosticsBoard(config.max_clients, config.max_reports_per_client,
                                             config.max_client_report_bytes, config.max_report_bytes)
    app[keys.report_jobs] = {"n": 0, "executor": None}
    app[keys.templates] = templates()
    if config.dem is not None or config.tiles is not None:
        from .tiles import TileService
        app[keys.tiles] = TileService(config)      # numpy and the renderer only from here
        app.cleanup_ctx.append(app[keys.tiles].cleanup_ctx)
    setup_routes(app)
    app.on_response_prepare.append(add_headers)
    app.on_shutdown.append(_wake_waiters)
    app.cleanup_ctx.append(_watch_and_build)
    app.cleanup_ctx.append(_report_thread)
    return app


async def _report_thread(app: web.Application):
    """One thread maps big client logs, so they never hold the event loop (nor pile up threads)."""
    jobs = app[keys.report_jobs]
    jobs["executor"] = ThreadPoolExecutor(max_workers=1, thread_name_prefix="shaderkit-reports")
    try:
        yield
    finally:
        await asyncio.to_thread(jobs["executor"].shutdown, wait=True)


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


FD_RESERVE = 128        # descriptors kept for the watcher, snapshot reads, logs, threads
REFUSAL = (b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
           b"Retry-After: 1\r\nConnection: close\r\nContent-Length: 64\r\n\r\n"
           + b'{"error": "too many open connections", "status": 503}'.ljust(63) + b"\n")


def raise_fd_limit() -> int:
    """Raise the soft RLIMIT_NOFILE to the hard one where allowed; the soft limit in force."""
    try:
        import resource
    except ImportError:     # not POSIX
        return 1 << 16
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    wanted = hard if hard != resource.RLIM_INFINITY else max(soft, 1 << 16)
    if soft != resource.RLIM_INFINITY and soft < wanted:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (wanted, hard))
            soft = wanted
        except (ValueError, OSError):
            pass
    return soft if soft != resource.RLIM_INFINITY else 1 << 20


@dataclass
class ConnectionLimiter:
    """Open TCP connections, capped below the descriptor limit: over the cap a connection
    gets a canned 503 and is closed at once, without a handler, a log line or a traceback."""
    cap: int
    open: int = 0
    refused: int = 0
    peak: int = 0
    _warned: float = field(default=0.0, repr=False)

    def protocol(self, factory):
        return lambda: _Guard(self, factory)

    def refuse(self, transport) -> None:
        self.refused += 1
        now = time.monotonic()
        if now - self._warned > 10:      # one line per 10 s however hard the flood
            self._warned = now
            log.warning("%d open connections (limit %d): refusing new ones (%d so far)",
                        self.open, self.cap, self.refused)
        try:
            transport.write(REFUSAL)
        finally:
            transport.close()


class _Guard(asyncio.Protocol):
    """Counts a connection and hands it to aiohttp's handler, or refuses it over the cap."""
    __slots__ = ("limiter", "factory", "inner")

    def __init__(self, limiter: ConnectionLimiter, factory):
        self.limiter, self.factory, self.inner = limiter, factory, None

    def connection_made(self, transport) -> None:
        lim = self.limiter
        if lim.open >= lim.cap:
            lim.refuse(transport)
            return
        lim.open += 1
        lim.peak = max(lim.peak, lim.open)
        self.inner = self.factory()
        self.inner.connection_made(transport)

    def data_received(self, data: bytes) -> None:
        if self.inner is not None:
            self.inner.data_received(data)

    def eof_received(self):
        return self.inner.eof_received() if self.inner is not None else None

    def pause_writing(self) -> None:
        if self.inner is not None:
            self.inner.pause_writing()

    def resume_writing(self) -> None:
        if self.inner is not None:
            self.inner.resume_writing()

    def connection_lost(self, exc) -> None:
        inner, self.inner = self.inner, None
        if inner is not None:
            self.limiter.open -= 1
            inner.connection_lost(exc)


class _GuardedSite(web.TCPSite):
    """``TCPSite`` whose connections go through a ``ConnectionLimiter``."""

    def __init__(self, runner: web.AppRunner, host: str, port: int, limiter: ConnectionLimiter):
        super().__init__(runner, host, port)
        self.limiter = limiter

    async def start(self) -> None:
        await web.BaseSite.start(self)
        server = self._runner.server
        assert server is not None
        self._server = await asyncio.get_running_loop().create_server(
            self.limiter.protocol(server), self._host, self._port, backlog=self._backlog,
            reuse_address=self._reuse_address, reuse_port=self._reuse_port)
        self._bound_port = self._server.sockets[0].getsockname()[1] if self._server.sockets else self._port


def _quiet_accept_errors(loop: asyncio.AbstractEventLoop, previous):
    """asyncio logs a traceback per failed accept() (EMFILE): one line per 10 s instead."""
    last = [0.0]

    def handler(loop, context):
        exc = context.get("exception")
        if isinstance(exc, OSError) and "accept" in str(context.get("message", "")):
            now = time.monotonic()
            if now - last[0] > 10:
                last[0] = now
                log.warning("cannot accept connections: %s", exc.strerror or exc)
            return
        if previous is not None:
            previous(loop, context)
        else:
            loop.default_exception_handler(context)
    return handler


@dataclass
class RunningServer:
    app: web.Application
    runner: web.AppRunner
    host: str
    port: int
    limiter: ConnectionLimiter | None = None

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
    soft = raise_fd_limit()
    limiter = ConnectionLimiter(max(8, min(config.max_connections, soft - FD_RESERVE)))
    loop = asyncio.get_running_loop()
    previous = loop.get_exception_handler()
    if getattr(previous, "__name__", "") != "handler":
        loop.set_exception_handler(_quiet_accept_errors(loop, previous))
    # handler_cancellation: a waiting handler ends the moment its client disconnects;
    # keepalive_timeout: idle connections, and connections that never finish a request head
    runner = web.AppRunner(app, access_log=None, shutdown_timeout=5, handler_cancellation=True,
                           keepalive_timeout=config.idle_timeout_s)
    await runner.setup()
    try:
        site = _GuardedSite(runner, config.host, config.port, limiter)
        await site.start()
    except OSError as err:
        await runner.cleanup()
        raise ServerError(f"cannot listen on {config.host}:{config.port}: {err.strerror}") from None
    port = runner.addresses[0][1]
    return RunningServer(app, runner, config.host, port, limiter)


def run(config: ServerConfig) -> int:
    """Serve until interrupted (the ``serve`` command); returns the exit code (0 on Ctrl+C
    or SIGTERM: both stop the server cleanly)."""
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.INFO, format="shaderkit: %(message)s", stream=sys.stderr)
    if not config.loopback_only:
        log.warning("listening on %s: the shader sources are readable from the network", config.host)

    async def serve() -> None:
        server = await start_server(config)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError):   # not the main thread, or Windows
                pass
        log.info("serving %s on %s/ (Ctrl+C to stop; at most %d connections)", config.root,
                 server.url, server.limiter.cap)
        try:
            await stop.wait()
        finally:
            log.info("stopping")
            await server.close()

    try:
        asyncio.run(serve())
    except KeyboardInterrupt:       # a second Ctrl+C while stopping
        return 130
    return 0
