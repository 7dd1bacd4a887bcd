"""Tile sources: a tile folder, an HTTP tile server with a disk cache, a DEM, or a combination.

Every source offers ``fetch(tile) -> TileData`` (404 / missing file / no data = an empty tile,
never an exception), ``height_range(tile)`` (metres, None = unknown), ``coverage`` (Mercator
bounds or None for the whole world), ``max_zoom``, ``name`` and ``close()``.  Real failures are
errors: a server that is down or times out (TileServerError), a corrupt file (TileFormatError).

URL and path patterns take ``{z}``, ``{x}``, ``{y}`` (TMS, y from the south) and ``{y_xyz}``.
"""

from __future__ import annotations

import os
import socket
import tempfile
import urllib.error
import urllib.request
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Protocol

from shaderkit.renderer.errors import SourceReadError, TileServerError, UsageError

from .geo import Bounds, TileId
from .heights import (
    read_height_png,
    read_ortho_image,
    split_nodata_flag,
    with_nodata_flag,
    write_height_png,
    write_ortho_jpeg,
)
from .tiledata import TileData

# The original's servers (REFERENCE.md section 1); online only, coverage Austria.
ALPINE_HEIGHT_URL = "https://alpinemaps.cg.tuwien.ac.at/tiles/alpine_png/{z}/{x}/{y}.png"
ALPINE_ORTHO_URL = "https://gataki.cg.tuwien.ac.at/raw/basemap/tiles/{z}/{y_xyz}/{x}.jpeg"
HEIGHT_PATTERN = "{z}/{x}/{y}.png"
ORTHO_PATTERN = "{z}/{x}/{y}.jpeg"
ORTHO_ATTRIBUTION = "Orthophoto: basemap.at (CC BY 4.0)"

_NOT_FOUND = b""  # negative disk-cache entry: the server said 404
METADATA_NAME = "metadata.json"  # written by the pyramid builder (pyramid.py)


def read_metadata(root) -> dict | None:
    """A tile folder's ``metadata.json`` (pyramid.py writes it), None where there is none."""
    import json

    path = Path(root) / METADATA_NAME
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as err:
        raise UsageError(f"{path}: unreadable tile metadata ({err})") from None
    return meta if isinstance(meta, dict) else None


class TileSource(Protocol):
    name: str
    max_zoom: int
    coverage: Bounds | None

    def fetch(self, tile: TileId) -> TileData: ...

    def height_range(self, tile: TileId) -> tuple[float, float] | None: ...

    def close(self) -> None: ...


def format_pattern(pattern: str, tile: TileId) -> str:
    tile = TileId(*tile).validated()
    try:
        return pattern.format(z=tile.z, x=tile.x, y=tile.y, y_xyz=tile.y_xyz)
    except (KeyError, IndexError, ValueError) as err:
        raise UsageError(f"tile pattern {pattern!r}: {err!r}; use {{z}} {{x}} {{y}} {{y_xyz}}") from None


def _check_zoom(max_zoom: int) -> int:
    if not 0 <= int(max_zoom) <= 30:
        raise UsageError(f"max_zoom must be 0..30, got {max_zoom}")
    return int(max_zoom)


class FolderTileSource:
    """Tiles on disk: heights ``root/{z}/{x}/{y}.png`` and ortho ``root/{z}/{x}/{y}.jpeg`` by default.

    Either pattern may be None (heights-only or ortho-only folder).  A missing file is an empty
    tile (or no ortho); a corrupt file is a TileFormatError.  A folder written by the pyramid
    builder (pyramid.py) has a ``metadata.json``: its bounds become ``coverage``, its max zoom
    ``max_zoom`` (unless given), and ``height_range`` is each tile's own range (read once, cached),
    so the folder selects the same tiles as the DEM it was made from.  A tile's no-data flag
    (B = 255, written by the pyramid builder) becomes ``TileData.valid`` (None when all B = 0,
    as in the original's tiles) and ``height_rgb`` gets B = 0 back (the DEM source's bytes), so
    the renderer cuts the surface there as over the DEM itself.
    """

    def __init__(self, root, *, heights: str | None = HEIGHT_PATTERN, ortho: str | None = ORTHO_PATTERN,
                 max_zoom: int | None = None, coverage: Bounds | None = None):
        from .lru import LRUCache

        self.root = Path(root)
        if not self.root.is_dir():
            raise SourceReadError(f"{self.root}: tile folder not found")
        self.heights_pattern = heights
        self.ortho_pattern = ortho
        self.metadata = read_metadata(self.root) if heights == HEIGHT_PATTERN else None
        meta = self.metadata or {}
        if max_zoom is None:
            max_zoom = int(meta.get("maxzoom", 18))
        self.max_zoom = _check_zoom(max_zoom)
        if coverage is None and "bounds_mercator" in meta:
            coverage = Bounds(*(float(v) for v in meta["bounds_mercator"]))
        self.coverage = coverage
        self.name = f"folder {self.root}"
        self._ranges: LRUCache = LRUCache(4096)

    def _read(self, pattern: str | None, tile: TileId) -> tuple[bytes, str] | None:
        if pattern is None:
            return None
        path = self.root / format_pattern(pattern, tile)
        try:
            return path.read_bytes(), str(path)
        except FileNotFoundError:
            return None
        except OSError as err:
            raise SourceReadError(f"{path}: {err.strerror or err}") from None

    def fetch(self, tile: TileId) -> TileData:
        tile = TileId(*tile)
        height = self._read(self.heights_pattern, tile)
        ortho = self._read(self.ortho_pattern, tile)
        rgb, valid = split_nodata_flag(read_height_png(*height)) if height else (None, None)
        return TileData(tile, rgb, read_ortho_image(*ortho) if ortho else None, valid)

    def height_range(self, tile: TileId) -> tuple[float, float] | None:
        if self.metadata is None:
            return None

        def create():
            height = self._read(self.heights_pattern, TileId(*tile))
            if height is None:
                return None
            from .heights import decode_heights

            h = decode_heights(read_height_png(*height))
            return max(float(h.min()) - 1.0 / 16.0, 0.0), float(h.max()) + 1.0 / 16.0
        return self._ranges.get_or_create(TileId(*tile), create)

    def close(self) -> None:
        pass


class HttpTileSource:
    """Tiles from an HTTP server (the original's URL patterns by default), cached on disk.

    ``timeout`` (seconds) bounds every request.  404 is an empty tile (heights) or no ortho, and is
    cached as such; connection failures, timeouts and other statuses raise TileServerError with
    the URL.  Cache layout: ``cache_dir/heights/{z}/{x}/{y}.png``, ``cache_dir/ortho/...jpeg``;
    files are written atomically, so an interrupted download never leaves a broken tile.
    """

    def __init__(self, heights_url: str | None = ALPINE_HEIGHT_URL, ortho_url: str | None = ALPINE_ORTHO_URL, *,
                 cache_dir=None, timeout: float = 5.0, max_zoom: int = 18, coverage: Bounds | None = None,
                 user_agent: str = "shaderkit-renderer/0.1"):
        if heights_url is None and ortho_url is None:
            raise UsageError("HttpTileSource needs a heights URL or an ortho URL")
        for url in (heights_url, ortho_url):
            if url is not None and not url.startswith(("http://", "https://")):
                raise UsageError(f"tile URL {url!r} must start with http:// or https://")
        if not timeout > 0:
            raise UsageError(f"timeout must be > 0 s, got {timeout}")
        self.heights_url = heights_url
        self.ortho_url = ortho_url
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        self.timeout = float(timeout)
        self.max_zoom = _check_zoom(max_zoom)
        self.coverage = coverage
        self.user_agent = user_agent
        self.name = f"http {heights_url or ortho_url}"
        self.requests = 0  # network requests made (cache hits excluded)

    def _cache_path(self, layer: str, tile: TileId, ext: str) -> Path | None:
        if self.cache_dir is None:
            return None
        return self.cache_dir / layer / str(tile.z) / str(tile.x) / f"{tile.y}.{ext}"

    def _download(self, url: str) -> bytes | None:
        self.requests += 1
        request = urllib.request.Request(url, headers={"User-Agent": self.user_agent})
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                return response.read()
        except urllib.error.HTTPError as err:
            err.close()
            if err.code == 404:
                return None
            raise TileServerError(url, f"HTTP {err.code} {err.reason}", status=err.code) from None
        except TimeoutError:
            raise TileServerError(url, f"timed out after {self.timeout:g} s") from None
        except urllib.error.URLError as err:
            reason = err.reason
            if isinstance(reason, (TimeoutError, socket.timeout)):
                raise TileServerError(url, f"timed out after {self.timeout:g} s") from None
            raise TileServerError(url, f"tile server unreachable ({reason})") from None
        except (ConnectionError, OSError) as err:
            raise TileServerError(url, f"connection failed ({err})") from None

    def _get(self, pattern: str | None, layer: str, ext: str, tile: TileId) -> tuple[bytes, str] | None:
        if pattern is None:
            return None
        url = format_pattern(pattern, tile)
        cached = self._cache_path(layer, tile, ext)
        if cached is not None:
            try:
                data = cached.read_bytes()
                return (data, str(cached)) if data != _NOT_FOUND else None
            except FileNotFoundError:
                pass
        data = self._download(url)
        if cached is not None:
            _write_atomic(cached, _NOT_FOUND if data is None else data)
        return None if data is None else (data, url)

    def fetch(self, tile: TileId) -> TileData:
        tile = TileId(*tile)
        height = self._get(self.heights_url, "heights", "png", tile)
        ortho = self._get(self.ortho_url, "ortho", "jpeg", tile)
        rgb, valid = split_nodata_flag(read_height_png(*height)) if height else (None, None)
        return TileData(tile, rgb, read_ortho_image(*ortho) if ortho else None, valid)

    def height_range(self, tile: TileId) -> tuple[float, float] | None:
        return None

    def close(self) -> None:
        pass


class CombinedTileSource:
    """Heights from one source, ortho photos from another (e.g. a DEM plus an ortho folder)."""

    def __init__(self, heights: TileSource, ortho: TileSource):
        self.heights = heights
        self.ortho = ortho
        self.max_zoom = heights.max_zoom
        self.coverage = heights.coverage
        self.name = f"{heights.name} + ortho {ortho.name}"

    def fetch(self, tile: TileId) -> TileData:
        base = self.heights.fetch(tile)
        if base.empty:
            return base
        return TileData(base.tile, base.height_rgb, self.ortho.fetch(tile).ortho, base.valid)

    def height_range(self, tile: TileId) -> tuple[float, float] | None:
        return self.heights.height_range(tile)

    def close(self) -> None:
        self.heights.close()
        self.ortho.close()


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as out:
            out.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def fetch_all(source: TileSource, tiles: Iterable[TileId], workers: int = 8) -> dict[TileId, TileData]:
    """Fetch many tiles in parallel threads (HTTP latency overlaps); the first error propagates."""
    tiles = list(dict.fromkeys(TileId(*t) for t in tiles))
    if workers < 1:
        raise UsageError(f"workers must be >= 1, got {workers}")
    with ThreadPoolExecutor(max_workers=min(workers, max(len(tiles), 1))) as pool:
        return dict(zip(tiles, pool.map(source.fetch, tiles)))


def write_tile_folder(source: TileSource, tiles: Iterable[TileId], root, *, heights: str = HEIGHT_PATTERN,
                      ortho: str = ORTHO_PATTERN) -> list[TileId]:
    """Write the non-empty tiles of ``source`` as a tile folder; returns the tiles written."""
    root = Path(root)
    written = []
    for tile in tiles:
        data = source.fetch(tile)
        if data.empty:
            continue
        _write_atomic(root / format_pattern(heights, tile),
                      write_height_png(with_nodata_flag(data.height_rgb, data.valid)))
        if data.ortho is not None:
            _write_atomic(root / format_pattern(ortho, tile), write_ortho_jpeg(data.ortho))
        written.append(TileId(*tile))
    return written


def open_dem_source(path: str | os.PathLike, **kwargs) -> TileSource:
    """A DEM file as a tile source: ``.npz`` (with a ``crs`` key) in memory, anything else through
    rasterio (GeoTIFF, COG, any CRS; raster.py).  A folder or a height tile is a clear error."""
    from .dem import read_npz
    from .demtiles import DemTileSource
    from .raster import RasterTileSource, check_dem_path

    path = check_dem_path(path)
    if path.suffix.lower() == ".npz":
        return DemTileSource(read_npz(path), **kwargs)
    return RasterTileSource(path, **kwargs)


def check_tile_folder(root) -> Path:
    """A folder that looks like a ``{z}/{x}/{y}.png`` tile tree, else one clear error."""
    from .raster import describe_path

    root = Path(root)
    kind = describe_path(root)
    if kind == "missing":
        raise SourceReadError(f"{root}: tile folder not found")
    if kind == "tile":
        raise SourceReadError(f"{root}: is a single height tile; --tiles takes the root folder of its "
                              "{z}/{x}/{y}.png tree")
    if kind in ("raster", "npz"):
        raise SourceReadError(f"{root}: is a file, not a tile folder (a DEM? use --dem FILE)")
    zooms = [p for p in root.iterdir() if p.is_dir() and p.name.isdigit()] if root.is_dir() else []
    if not zooms:
        raise SourceReadError(f"{root}: not a tile tree (no {{z}}/{{x}}/{{y}}.png zoom folders in it)")
    return root


def open_source(spec: str | os.PathLike | None = None, *, cache_dir=None, timeout: float = 5.0,
                ortho: str | os.PathLike | None = None) -> TileSource:
    """A source from one string: None/"default" = the embedded DEM; ``http(s)://...`` = a height URL
    pattern; ``"alpinemaps"`` = the original servers; a folder = a tile folder; any other file = a
    DEM (``.npz`` in memory, else through rasterio: GeoTIFF, COG, any CRS GDAL knows).
    ``ortho`` (a folder) adds ortho photos to a DEM or height-only source.
    """
    from .dem import load_jacksboro
    from .demtiles import DemTileSource

    text = None if spec is None else os.fspath(spec)
    if text is None or text == "default":
        source: TileSource = DemTileSource(load_jacksboro())
    elif text == "alpinemaps":
        source = HttpTileSource(cache_dir=cache_dir, timeout=timeout)
    elif text.startswith(("http://", "https://")):
        source = HttpTileSource(text, None, cache_dir=cache_dir, timeout=timeout)
    elif Path(text).is_file() or Path(text).suffix.lower() in (".tif", ".tiff", ".npz"):
        source = open_dem_source(text)
    else:
        source = FolderTileSource(text)
    if ortho is not None:
        source = CombinedTileSource(source, FolderTileSource(ortho, heights=None))
    return source
