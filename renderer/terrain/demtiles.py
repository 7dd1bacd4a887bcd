"""A DEM as a lazy source of 65 x 65 Web Mercator height tiles in the original encoding.

Per tile: the 65 x 65 vertex grid (edge to edge, row 0 = north) is reprojected Mercator ->
lon/lat exactly and sampled bilinearly from a box-filtered pyramid level chosen by zoom alone
(the first level whose cell is at most the tile's vertex spacing along longitude), so coarse
tiles average instead of aliasing, and neighbours at one zoom share their border samples exactly.

Nodata: filled once for the whole raster (push-pull through a NaN-aware mean pyramid, then a
few relaxation steps so the fill has no steps), so every tile samples one continuous surface and
shared borders agree.  A separate coverage pyramid says which samples rest on real data: the
tile's ``valid`` mask (coverage >= 0.5).  A tile with no valid sample is a NoDataTileError
(``fetch`` turns it into an empty tile).  Outside the raster heights clamp to the edge.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from shaderkit.renderer.errors import NoDataTileError, UsageError

from .dem import DemRaster
from .geo import (
    EARTH_RADIUS,
    ORIGIN_SHIFT,
    Bounds,
    TileId,
    mercator_bounds_of_lonlat,
    mercator_to_lonlat,
    tile_lonlat_bounds,
    tile_vertex_grid,
)
from .heights import MAX_HEIGHT, TILE_SIZE, encode_heights
from .lru import LRUCache
from .tiledata import TileData

_FILL_RELAXATION_STEPS = 16
_VALID_THRESHOLD = 0.5
_EXTRA_ZOOM = 2  # beyond the data's resolution: a bilinear surface, so close views are not faceted


def _pad_even(a: np.ndarray, value=None) -> np.ndarray:
    pad = ((0, a.shape[0] % 2), (0, a.shape[1] % 2))
    if pad == ((0, 0), (0, 0)):
        return a
    return np.pad(a, pad, mode="edge") if value is None else np.pad(a, pad, constant_values=value)


def _blocks(a: np.ndarray) -> np.ndarray:
    r, c = a.shape
    return a.reshape(r // 2, 2, c // 2, 2)


def _nanmean_down(a: np.ndarray) -> np.ndarray:
    b = _blocks(_pad_even(a, np.nan))
    count = np.sum(~np.isnan(b), axis=(1, 3))
    total = np.nansum(b, axis=(1, 3))
    return np.divide(total, count, out=np.full(total.shape, np.nan, dtype=np.float32), where=count > 0)


def fill_nodata(heights: np.ndarray) -> np.ndarray:
    """NaN cells -> a smooth continuation of the valid ones (push-pull, then relaxation)."""
    holes = np.isnan(heights)
    if not holes.any():
        return heights.astype(np.float32, copy=True)
    levels = [heights.astype(np.float32)]
    while np.isnan(levels[-1]).any() and max(levels[-1].shape) > 1:
        levels.append(_nanmean_down(levels[-1]))
    for i in range(len(levels) - 2, -1, -1):
        fine = levels[i]
        coarse = np.repeat(np.repeat(levels[i + 1], 2, axis=0), 2, axis=1)[:fine.shape[0], :fine.shape[1]]
        levels[i] = np.where(np.isnan(fine), coarse, fine)
    filled = levels[0]
    for _ in range(_FILL_RELAXATION_STEPS):
        p = np.pad(filled, 1, mode="edge")
        mean = 0.25 * (p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:])
        filled = np.where(holes, mean, filled).astype(np.float32)
    return filled


def bilinear_window(level: np.ndarray, off_r: int, off_c: int, n_r: int, n_c: int,
                    rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Sample at fractional cell-centre coordinates of a level of n_r x n_c cells, clamped to its
    edge, from ``level``: the window of it at (off_r, off_c) that holds the samples' cells."""
    rows = np.clip(rows, 0.0, n_r - 1.0)
    cols = np.clip(cols, 0.0, n_c - 1.0)
    r0 = np.minimum(np.floor(rows).astype(np.intp), n_r - 2) if n_r > 1 else np.zeros(rows.shape, np.intp)
    c0 = np.minimum(np.floor(cols).astype(np.intp), n_c - 2) if n_c > 1 else np.zeros(cols.shape, np.intp)
    r1 = np.minimum(r0 + 1, n_r - 1)
    c1 = np.minimum(c0 + 1, n_c - 1)
    fr = rows - r0
    fc = cols - c0
    lr0, lr1, lc0, lc1 = r0 - off_r, r1 - off_r, c0 - off_c, c1 - off_c
    top = level[lr0, lc0] * (1.0 - fc) + level[lr0, lc1] * fc
    bottom = level[lr1, lc0] * (1.0 - fc) + level[lr1, lc1] * fc
    return top * (1.0 - fr) + bottom * fr


def _bilinear(level: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Sample at fractional cell-centre coordinates, clamped to the edge."""
    return bilinear_window(level, 0, 0, *level.shape, rows, cols)


class _Pyramid:
    """Mean (sampling), coverage, min and max levels of the filled raster; level k = 2^k cells."""

    def __init__(self, dem: DemRaster):
        valid = (~np.isnan(dem.heights)).astype(np.float32)
        filled = fill_nodata(dem.heights)
        self.mean = [filled]
        self.coverage = [valid]
        self.low = [filled]
        self.high = [filled]
        while max(self.mean[-1].shape) > 1:
            self.mean.append(_blocks(_pad_even(self.mean[-1])).mean(axis=(1, 3), dtype=np.float64)
                             .astype(np.float32))
            self.coverage.append(_blocks(_pad_even(self.coverage[-1], 0.0)).mean(axis=(1, 3)))
            self.low.append(_blocks(_pad_even(self.low[-1])).min(axis=(1, 3)))
            self.high.append(_blocks(_pad_even(self.high[-1])).max(axis=(1, 3)))

    @property
    def top(self) -> int:
        return len(self.mean) - 1


class DemTileSource:
    """Tiles of a DemRaster, generated on first request and kept in an LRU cache.

    Implements the tile-source interface (``fetch``, ``height_range``, ``coverage``, ``max_zoom``).
    """

    def __init__(self, dem: DemRaster, *, max_zoom: int | None = None, cache_size: int = 512):
        self.dem = dem
        self.name = f"DEM {dem.name}"
        self.native_zoom = native_zoom(dem)
        self.max_zoom = min(18, self.native_zoom + _EXTRA_ZOOM) if max_zoom is None else int(max_zoom)
        if not 0 <= self.max_zoom <= 30:
            raise UsageError(f"max_zoom must be 0..30, got {max_zoom}")
        self.coverage: Bounds = mercator_bounds_of_lonlat(dem.bounds)
        self._cache: LRUCache[TileId, TileData] = LRUCache(cache_size)
        self._pyramid: _Pyramid | None = None
        self._lock = threading.Lock()

    @property
    def cache(self) -> LRUCache:
        return self._cache

    def _levels(self) -> _Pyramid:
        with self._lock:  # built once, on the first tile: opening a DEM stays cheap
            if self._pyramid is None:
                self._pyramid = _Pyramid(self.dem)
            return self._pyramid

    def _sampling_level(self, z: int) -> int:
        spacing_cells = (360.0 / (1 << z) / (TILE_SIZE - 1)) / self.dem.cell_lon
        level = int(math.floor(math.log2(spacing_cells))) if spacing_cells >= 1.0 else 0
        return min(max(level, 0), self._levels().top)

    def _unwrap(self, lon: np.ndarray) -> np.ndarray:
        return np.where(lon < self.dem.west, lon + 360.0, lon) if self.dem.east > 180.0 else lon

    def _overlaps(self, tile: TileId) -> bool:
        b = tile_lonlat_bounds(tile)
        d = self.dem.bounds
        west, east = (b.xmin + 360.0, b.xmax + 360.0) if d.xmax > 180.0 and b.xmax <= d.xmin else (b.xmin, b.xmax)
        return Bounds(west, b.ymin, east, b.ymax).intersects(d)

    def height_tile(self, tile: TileId) -> TileData:
        """Generate (uncached) the tile; NoDataTileError when no sample rests on real data."""
        tile = TileId(*tile).validated()
        if not self._overlaps(tile):
            raise NoDataTileError(tile, self.name)
        pyramid = self._levels()
        level = self._sampling_level(tile.z)
        xs, ys = tile_vertex_grid(tile, TILE_SIZE)
        lon, lat = mercator_to_lonlat(xs, ys)
        lon = self._unwrap(lon)
        scale = float(1 << level)
        cols = (lon - self.dem.west) / self.dem.cell_lon / scale - 0.5
        rows = (self.dem.north - lat) / self.dem.cell_lat / scale - 0.5
        heights = _bilinear(pyramid.mean[level], rows, cols)
        coverage = _bilinear(np.pad(pyramid.coverage[level], 1), rows + 1.0, cols + 1.0)
        valid = coverage >= _VALID_THRESHOLD
        if not valid.any():
            raise NoDataTileError(tile, self.name)
        return TileData(tile, encode_heights(heights), None, None if valid.all() else valid)

    def fetch(self, tile: TileId) -> TileData:
        """The tile from the cache or generated; an empty TileData where there is no data."""
        def create() -> TileData:
            try:
                return self.height_tile(tile)
            except NoDataTileError:
                return TileData(TileId(*tile))
        return self._cache.get_or_create(TileId(*tile), create)

    def height_range(self, tile: TileId) -> tuple[float, float] | None:
        """Conservative (min, max) metres of the tile's heights, without generating it; None = no data."""
        if not self._overlaps(tile):
            return None
        pyramid = self._levels()
        b = tile_lonlat_bounds(tile)
        # the sampling level's bilinear footprint reaches one of its cells beyond the tile
        margin = float(1 << self._sampling_level(tile.z)) + 1.0
        c0 = (b.xmin - self.dem.west) / self.dem.cell_lon - margin
        c1 = (b.xmax - self.dem.west) / self.dem.cell_lon + margin
        r0 = (self.dem.north - b.ymax) / self.dem.cell_lat - margin
        r1 = (self.dem.north - b.ymin) / self.dem.cell_lat + margin
        n_r, n_c = self.dem.shape
        c0, c1 = min(max(c0, 0.0), n_c - 1.0), min(max(c1, 0.0), n_c - 1.0)
        r0, r1 = min(max(r0, 0.0), n_r - 1.0), min(max(r1, 0.0), n_r - 1.0)
        extent = max(c1 - c0, r1 - r0, 1.0)
        level = min(max(int(math.floor(math.log2(extent / 4.0))), 0) if extent > 4.0 else 0, pyramid.top)
        s = float(1 << level)
        rs = slice(int(r0 // s), int(r1 // s) + 1)
        cs = slice(int(c0 // s), int(c1 // s) + 1)
        lo = float(pyramid.low[level][rs, cs].min())
        hi = float(pyramid.high[level][rs, cs].max())
        step = 1.0 / 16.0  # the encoding rounds to 1/8 m
        return max(lo - step, 0.0), min(hi + step, MAX_HEIGHT)

    def close(self) -> None:
        self._cache.clear()


def native_zoom(dem: DemRaster) -> int:
    """The first zoom whose vertex spacing on the ground is no coarser than the DEM's cells."""
    lat_c = math.radians(0.5 * (dem.north + dem.south))
    cell_m = EARTH_RADIUS * min(math.radians(dem.cell_lat), math.radians(dem.cell_lon) * math.cos(lat_c))
    ratio = 2.0 * ORIGIN_SHIFT * math.cos(lat_c) / ((TILE_SIZE - 1) * cell_m)
    return int(min(max(math.ceil(math.log2(ratio)), 0), 30))
