"""Terrain tiles from the server: ``serve --dem FILE | --tiles DIR [--ortho DIR]``.

::

    GET /tiles/{z}/{x}/{y}.png  -> a 65 x 65 height PNG in the original's encoding (TMS y)
    GET /ortho/{z}/{x}/{y}.jpeg -> an ortho photo, the folder's file unchanged (none: 404, or with
                                   ?absent=204 a 204 No Content for a tile of the grid: /view)
    GET /tiles/metadata.json    -> what is served (zoom range, Mercator bounds, patterns)

A tile folder (``--tiles``, e.g. ``cli.py tiles`` output) is served as files, byte for byte. A
DEM (``--dem``) is cut into tiles on demand by the renderer's tile code (``open_dem_source``:
``DemTileSource`` / ``RasterTileSource``), encoded by ``write_height_png`` with B = 255 over no data (``with_nodata_flag``: the original
writes B = 0 and reads only R and G; the viewer turns B into its mask), and kept in a bounded
in-memory LRU (bytes) and, with ``--tile-cache DIR``, on disk (``DIR/<fingerprint of the DEM>/
{z}/{x}/{y}.png``, written atomically; an empty file marks a tile without data).

Work per request is bounded: a request reads or makes at most one tile, on one of
``max_tile_jobs`` worker threads (an ``asyncio.Semaphore`` in front of them); concurrent
requests for one tile share one job; beyond ``max_jobs + max_queue`` distinct jobs a request
is refused (``TilesBusy``: 503 with ``Retry-After``). Coordinates are checked before any work:
``z/x/y`` must be canonical decimal integers in the grid of zoom ``z``, within the source's
zoom range and Mercator coverage, else ``TileNotFound`` (404).

This module imports neither numpy nor the renderer at import time: ``serve`` without ``--dem``
or ``--tiles`` starts without them. It knows nothing of HTTP: routes.py maps its results.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import os
import re
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from .config import ServerConfig, ServerConfigError

log = logging.getLogger("shaderkit.server")

HEIGHTS, ORTHO = "heights", "ortho"
EXTENSIONS = {HEIGHTS: "png", ORTHO: "jpeg"}
CONTENT_TYPES = {HEIGHTS: "image/png", ORTHO: "image/jpeg"}
TILE_ENCODING = "rg-height+b-nodata"    # part of the disk cache's name: bump when the PNG changes
MAX_ZOOM = 30                      # as renderer.terrain.geo.MAX_ZOOM
MAX_TILE_FILE = 4 * 1024 * 1024    # a served file over this is refused (a height tile is ~15 KiB)
ENTRY_OVERHEAD = 256               # bytes charged per cache entry besides its body
_INT = r"(0|[1-9][0-9]{0,9})"      # canonical decimal: one URL per tile, nothing huge
_TILE_PATH = {layer: re.compile(rf"{_INT}/{_INT}/{_INT}\.{ext}", re.ASCII)
              for layer, ext in EXTENSIONS.items()}


class TileNotFound(LookupError):
    """No such tile: malformed, out of range, outside the data, or no file (404)."""


class TilesBusy(RuntimeError):
    """Too many tiles being made or waiting (503, retry)."""


class TileSourceFailed(RuntimeError):
    """The source failed on a valid tile (an unreadable file, a corrupt DEM window)."""


@dataclass(frozen=True)
class Tile:
    """What a tile request gets: the exact bytes and their strong ETag (content hash)."""
    body: bytes
    etag: str
    content_type: str


def content_etag(body: bytes) -> str:
    return f'"{hashlib.sha256(body).hexdigest()}"'


class _ByteLRU:
    """Tiles by (layer, z, x, y), bounded by their bytes; used on the event loop only."""

    _MISS = object()

    def __init__(self, capacity: int):
        self.capacity = capacity
        self.bytes = 0
        self.hits = self.misses = 0
        self._items: OrderedDict = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key):
        item = self._items.get(key, self._MISS)
        if item is self._MISS:
            self.misses += 1
            return self._MISS
        self._items.move_to_end(key)
        self.hits += 1
        return item

    @staticmethod
    def _cost(item) -> int:
        return ENTRY_OVERHEAD + (len(item.body) if item is not None else 0)

    def put(self, key, item) -> None:
        cost = self._cost(item)
        if cost > self.capacity:
            return
        old = self._items.pop(key, self._MISS)
        if old is not self._MISS:
            self.bytes -= self._cost(old)
        self._items[key] = item
        self.bytes += cost
        while self.bytes > self.capacity:
            _, dropped = self._items.popitem(last=False)
            self.bytes -= self._cost(dropped)


def _read_file(path: Path) -> bytes | None:
    """A tile file's bytes; None where there is none (or it is over MAX_TILE_FILE)."""
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size > MAX_TILE_FILE:
                log.warning("%s: %d bytes, over the %d byte tile limit: not served", path, size, MAX_TILE_FILE)
                return None
            return fh.read(MAX_TILE_FILE)
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        return None
    except OSError as err:
        raise TileSourceFailed(f"{path}: {err.strerror or err}") from None


def _fingerprint(path: Path) -> str:
    """Names the disk cache of one DEM file as it is now: its real path, size and mtime, and the
    tile encoding's version (TILE_ENCODING: a cache of tiles without the no-data flag is not reused)."""
    st = path.stat()
    text = f"{os.path.realpath(path)}|{st.st_size}|{st.st_mtime_ns}|{TILE_ENCODING}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class TileService:
    """The tile sources of one server and the bounded machinery that answers them."""

    def __init__(self, config: ServerConfig):
        from shaderkit.errors import ShaderkitError

        self.max_jobs = config.max_tile_jobs
        self.max_queue = config.max_tile_queue
        self.cache = _ByteLRU(config.tile_cache_bytes)
        self.source = None               # the DEM's tile source (generated tiles)
        self.heights_root: Path | None = None   # a tile folder (files served as they are)
        self.ortho_root: Path | None = None
        self.disk_cache: Path | None = None
        self.min_zoom, self.max_zoom = 0, MAX_ZOOM
        self.coverage = None             # Mercator Bounds, None = anywhere
        self.generated = 0               # tiles made from the DEM (tests, the status line)
        self._inflight: dict = {}
        self._executor: ThreadPoolExecutor | None = None
        self._sem: asyncio.Semaphore | None = None
        try:
            if config.dem is not None:
                self._open_dem(config)
            elif config.tiles is not None:
                self._open_folder(config.tiles)
            if config.ortho is not None:
                self.ortho_root = Path(config.ortho)
                if not self.ortho_root.is_dir():
                    raise ServerConfigError(f"--ortho {config.ortho}: not a folder (of {{z}}/{{x}}/{{y}}.jpeg files)")
        except ServerConfigError:
            raise
        except ShaderkitError as err:
            raise ServerConfigError(str(err)) from None
        except OSError as err:
            raise ServerConfigError(f"{err.filename or config.dem or config.tiles}: {err.strerror or err}") from None
        self.name = (f"DEM {config.dem}" if config.dem is not None else f"tile folder {config.tiles}")

    def _open_dem(self, config: ServerConfig) -> None:
        from shaderkit.renderer.terrain.tilesource import open_dem_source

        # the source's own TileData cache stays small: the PNG bytes are what is kept (below)
        self.source = open_dem_source(config.dem, cache_size=64)
        self.max_zoom = int(self.source.max_zoom)
        self.coverage = self.source.coverage
        if config.tile_cache_dir is not None:
            self.disk_cache = Path(config.tile_cache_dir) / _fingerprint(Path(config.dem))
            try:
                self.disk_cache.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                raise ServerConfigError(f"--tile-cache {config.tile_cache_dir}: {err.strerror or err}") from None

    def _open_folder(self, root: str) -> None:
        from shaderkit.renderer.terrain.geo import Bounds
        from shaderkit.renderer.terrain.tilesource import check_tile_folder, read_metadata

        self.heights_root = check_tile_folder(root)
        meta = read_metadata(self.heights_root) or {}
        try:
            self.min_zoom = int(meta.get("minzoom", 0))
            self.max_zoom = int(meta.get("maxzoom", MAX_ZOOM))
            if "bounds_mercator" in meta:
                self.coverage = Bounds(*(float(v) for v in meta["bounds_mercator"]))
        except (TypeError, ValueError):
            raise ServerConfigError(f"{root}/metadata.json: unusable zoom range or bounds") from None

    # -- lifetime (an aiohttp cleanup_ctx) --------------------------------------------------------
    async def cleanup_ctx(self, app):
        self._executor = ThreadPoolExecutor(max_workers=self.max_jobs, thread_name_prefix="shaderkit-tiles")
        self._sem = asyncio.Semaphore(self.max_jobs)
        log.info("tiles: %s, zoom %d..%d%s", self.name, self.min_zoom, self.max_zoom,
                 f", ortho {self.ortho_root}" if self.ortho_root else "")
        try:
            yield
        finally:
            for task in list(self._inflight.values()):
                task.cancel()
            executor, self._executor = self._executor, None
            await asyncio.to_thread(executor.shutdown, wait=True, cancel_futures=True)
            if self.source is not None:
                self.source.close()

    # -- requests ---------------------------------------------------------------------------------
    @property
    def has_ortho(self) -> bool:
        return self.ortho_root is not None or self.heights_root is not None

    def parse(self, layer: str, path: str):
        """``z/x/y.png`` -> a TileId in range, else TileNotFound (nothing is read)."""
        m = _TILE_PATH[layer].fullmatch(path)
        if m is None:
            raise TileNotFound(f"not a tile path: /{'tiles' if layer == HEIGHTS else 'ortho'}"
                               f"/{{z}}/{{x}}/{{y}}.{EXTENSIONS[layer]} with decimal integers")
        z, x, y = (int(g) for g in m.groups())
        if z > MAX_ZOOM or not (0 <= x < (1 << z) and 0 <= y < (1 << z)):
            raise TileNotFound(f"tile {z}/{x}/{y} is not in the grid (x, y in 0..2^z-1, z in 0..{MAX_ZOOM})")
        from shaderkit.renderer.terrain.geo import TileId, tile_bounds

        tile = TileId(z, x, y)
        if layer == HEIGHTS:
            if not self.min_zoom <= z <= self.max_zoom:
                raise TileNotFound(f"tile {tile}: zoom {z} is not served (zoom {self.min_zoom}..{self.max_zoom})")
            if self.coverage is not None and not tile_bounds(tile).intersects(self.coverage):
                raise TileNotFound(f"tile {tile} is outside the data")
        return tile

    async def get(self, layer: str, path: str) -> Tile:
        if layer == ORTHO and not self.has_ortho:
            raise TileNotFound("no ortho photos are served (serve --ortho DIR)")
        tile = self.parse(layer, path)
        key = (layer, tile.z, tile.x, tile.y)
        item = self.cache.get(key)
        if item is _ByteLRU._MISS:
            item = await self._load(key, layer, tile)
        if item is None:
            raise TileNotFound(f"no {'height tile' if layer == HEIGHTS else 'ortho photo'} {tile} here")
        return item

    async def _load(self, key, layer: str, tile):
        task = self._inflight.get(key)
        if task is None:
            if len(self._inflight) >= self.max_jobs + self.max_queue:
                raise TilesBusy(f"{len(self._inflight)} tiles are being made or waiting")
            task = asyncio.get_running_loop().create_task(self._run(key, layer, tile))
            self._inflight[key] = task
            task.add_done_callback(lambda t: self._done(key, t))
        return await asyncio.shield(task)    # a client that leaves does not cancel the others' tile

    def _done(self, key, task) -> None:
        if self._inflight.get(key) is task:
            del self._inflight[key]
        if not task.cancelled():
            task.exception()    # retrieved: waiters that left do not leave it "never retrieved"

    async def _run(self, key, layer: str, tile):
        if self._sem is None:      # used outside an app (a tool, a test): start lazily
            self._sem = asyncio.Semaphore(self.max_jobs)
        async with self._sem:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(max_workers=self.max_jobs,
                                                    thread_name_prefix="shaderkit-tiles")
            loop = asyncio.get_running_loop()
            body, cacheable = await loop.run_in_executor(self._executor, self._make, layer, tile)
        item = None if body is None else Tile(body, content_etag(body), CONTENT_TYPES[layer])
        if cacheable:
            self.cache.put(key, item)
        return item

    # -- on a worker thread ---------------------------------------------------------------------
    def _make(self, layer: str, tile) -> tuple[bytes | None, bool]:
        """(the tile's bytes or None, whether that answer may be cached)."""
        rel = Path(str(tile.z)) / str(tile.x) / f"{tile.y}.{EXTENSIONS[layer]}"
        if layer == ORTHO:
            body = _read_file((self.ortho_root or self.heights_root) / rel)
            return body, body is not None      # a missing file may appear later
        if self.heights_root is not None:
            body = _read_file(self.heights_root / rel)
            return body, body is not None
        return self._generate(tile, rel), True

    def _generate(self, tile, rel: Path) -> bytes | None:
        from shaderkit.errors import ShaderkitError
        from shaderkit.renderer.terrain.heights import with_nodata_flag, write_height_png
        from shaderkit.renderer.terrain.tilesource import _write_atomic

        cached = self.disk_cache / rel if self.disk_cache is not None else None
        if cached is not None:
            try:
                body = cached.read_bytes()
                return body or None            # empty file: known to have no data
            except FileNotFoundError:
                pass
            except OSError as err:
                log.warning("tile cache %s: %s", cached, err.strerror or err)
        try:
            data = self.source.fetch(tile)
            # B = 255 over no data (the original writes B = 0 and ignores it): the viewer's mask
            body = None if data.empty else write_height_png(with_nodata_flag(data.height_rgb, data.valid))
        except ShaderkitError as err:
            raise TileSourceFailed(f"tile {tile}: {err}") from None
        except Exception as err:    # a bug or a library's own error: logged in full, answered 500
            log.warning("tile %s of %s failed", tile, self.name, exc_info=True)
            raise TileSourceFailed(f"tile {tile}: {type(err).__name__}: {err}") from None
        self.generated += 1
        if cached is not None:
            try:
                _write_atomic(cached, body or b"")
            except OSError as err:
                log.warning("tile cache %s: %s", cached, err.strerror or err)
        return body

    # -- what is served ---------------------------------------------------------------------------
    def describe(self) -> dict:
        c = self.coverage
        return {"heights": "/tiles/{z}/{x}/{y}.png", "scheme": "tms", "tile_size": 65,
                "encoding": ("raw = R * 256 + G, height = raw / 8 metres, B = 255 where the sample is no "
                             "data (extrapolated), else 0 (RGB PNG, row 0 = north)"),
                "nodata": "B = 255",
                "ortho": "/ortho/{z}/{x}/{y}.jpeg" if self.has_ortho else None,
                "ortho_absent": ("404; with ?absent=204, 204 No Content for a tile of the grid without a photo"
                                 if self.has_ortho else None),
                "minzoom": self.min_zoom, "maxzoom": self.max_zoom,
                "bounds_mercator": None if c is None else [c.xmin, c.ymin, c.xmax, c.ymax],
                "source": self.name, "generated": self.heights_root is None,
                "limits": {"jobs": self.max_jobs, "queue": self.max_queue,
                           "cache_bytes": self.cache.capacity},
                "cache": {"tiles": len(self.cache), "bytes": self.cache.bytes, "hits": self.cache.hits,
                          "misses": self.cache.misses, "generated": self.generated}}
