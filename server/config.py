"""``ServerConfig``: every knob of the hot-reload server, validated once, immutable."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass

from shaderkit.build import SetSelection
from shaderkit.errors import ShaderkitError

DEFAULT_PORT = 5500                     # the original's hot-reload base URL: http://localhost:5500/
DEFAULT_EXTENSIONS = (".glsl", ".vert", ".frag", ".geom", ".comp", ".toml")
# The web build runs on another origin, usually a local dev server on some port.
DEFAULT_ORIGINS = ("http://localhost:*", "http://127.0.0.1:*", "http://[::1]:*")


class ServerError(ShaderkitError):
    """The server cannot start (root missing, port taken); the CLI prints it, exit code 2."""


class ServerConfigError(ServerError, ValueError):
    """A configuration value is out of range."""


@dataclass(frozen=True)
class ServerConfig:
    root: str = "shaders"
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    debounce_ms: int = 30
    manifest: str = "programs.toml"          # relative to root; absent: serve files only
    # "used" (what the manifest's variant sets reach), "defaults" (one variant per program),
    # "all" (the full matrix), a SetSelection, or a tuple of {"program": NAME, "defines": {...}}
    variants: object = "used"
    # "matrix": one residual text per stage and target plus a variant table (the matrix bundle
    # restricted to ``variants``: an edit republishes in tens of ms); "texts": every variant's
    # flattened texts (the bundle format of ``cli.py build``), for clients that cannot set
    # define lines themselves
    format: str = "matrix"
    allowed_origins: tuple[str, ...] = DEFAULT_ORIGINS   # "*", exact, or "http://host:*"
    extensions: tuple[str, ...] = DEFAULT_EXTENSIONS     # files taken into a snapshot
    watch: bool = True                       # False: rebuild only when asked (tests, one-shot)
    # bounds
    max_body_bytes: int = 256 * 1024
    max_waiters: int = 256                   # open long-polls + SSE streams together
    max_longpoll_s: float = 60.0
    default_longpoll_s: float = 25.0
    keep_revisions: int = 16                 # older revisions: 410 Gone
    max_clients: int = 64                    # diagnostics kept for this many clients
    max_reports_per_client: int = 32
    max_client_report_bytes: int = 1024 * 1024       # stored reports of one client (oldest go)
    max_report_bytes: int = 16 * 1024 * 1024         # stored reports of all clients together
    max_page_bytes: int = 1024 * 1024                # one GET /diagnostics page (then ?page=N+1)
    max_connections: int = 1024              # open TCP connections (beyond: 503 and closed)
    idle_timeout_s: float = 15.0             # keep-alive idle, and time to send a request head
    body_timeout_s: float = 10.0             # time to send a request body
    allowed_hosts: tuple[str, ...] = ()      # Host names served besides loopback ones
    max_file_bytes: int = 4 * 1024 * 1024
    max_tree_bytes: int = 64 * 1024 * 1024
    max_files: int = 4096
    max_build_errors: int = 20
    sse_ping_s: float = 15.0
    write_timeout_s: float = 10.0            # a client that reads slower than this is dropped
    settle_max_s: float = 2.0                # give up waiting for a quiet tree after this
    # terrain tiles (tiles.py): GET /tiles/{z}/{x}/{y}.png from a DEM or a tile folder
    dem: str | None = None                   # a DEM file: tiles made on demand
    tiles: str | None = None                 # a {z}/{x}/{y}.png folder: served as files
    ortho: str | None = None                 # a {z}/{x}/{y}.jpeg folder: GET /ortho/...
    tile_cache_dir: str | None = None        # tiles made from the DEM are kept here too
    tile_cache_bytes: int = 64 * 1024 * 1024     # tiles kept in memory (LRU)
    max_tile_jobs: int = 2                   # tiles made or read at once (worker threads)
    max_tile_queue: int = 64                 # tiles waiting for a worker; beyond: 503

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ServerConfigError(f"port {self.port} is not in 0..65535")
        if not 0 <= self.debounce_ms <= 10_000:
            raise ServerConfigError(f"--debounce-ms {self.debounce_ms} is not in 0..10000")
        if self.variants not in ("used", "all", "defaults") and not isinstance(self.variants, SetSelection) \
                and not (isinstance(self.variants, tuple)
                         and all(isinstance(r, dict) and "program" in r for r in self.variants)):
            raise ServerConfigError("variants must be 'used', 'all', 'defaults', a SetSelection or a tuple "
                                    "of {'program': NAME, 'defines': {...}} requests")
        if self.format not in ("matrix", "texts"):
            raise ServerConfigError(f"format must be 'matrix' or 'texts', not {self.format!r}")
        for name in ("max_body_bytes", "max_waiters", "keep_revisions", "max_clients",
                     "max_reports_per_client", "max_file_bytes", "max_tree_bytes", "max_files",
                     "max_build_errors", "max_client_report_bytes", "max_report_bytes",
                     "max_page_bytes", "max_connections"):
            if getattr(self, name) < 1:
                raise ServerConfigError(f"{name} must be at least 1")
        if not 0 < self.default_longpoll_s <= self.max_longpoll_s:
            raise ServerConfigError("default_longpoll_s must be in (0, max_longpoll_s]")
        for name in ("idle_timeout_s", "body_timeout_s"):
            if not getattr(self, name) > 0:
                raise ServerConfigError(f"{name} must be > 0")
        for host in self.allowed_hosts:
            if not host or any(c in host for c in "/ \t"):
                raise ServerConfigError(f"allowed host {host!r} is not a host name")
        if self.dem is not None and self.tiles is not None:
            raise ServerConfigError("--dem and --tiles are exclusive: tiles come from one source")
        if self.ortho is not None and self.dem is None and self.tiles is None:
            raise ServerConfigError("--ortho needs --dem FILE or --tiles DIR")
        if self.tile_cache_dir is not None and self.dem is None:
            raise ServerConfigError("--tile-cache needs --dem FILE (a tile folder is served as it is)")
        if not 1 <= self.max_tile_jobs <= 64:
            raise ServerConfigError("max_tile_jobs must be in 1..64")
        if self.max_tile_queue < 0 or self.tile_cache_bytes < 0:
            raise ServerConfigError("max_tile_queue and tile_cache_bytes must be >= 0")
        for origin in self.allowed_origins:
            if origin != "*" and "://" not in origin:
                raise ServerConfigError(f"allowed origin {origin!r} is not '*' or scheme://host[:port]")

    @property
    def debounce_s(self) -> float:
        return self.debounce_ms / 1000.0

    @property
    def loopback_only(self) -> bool:
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return self.host == "localhost"
