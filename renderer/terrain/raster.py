"""DEMs through rasterio (GDAL): any CRS GDAL knows, tiled / compressed GeoTIFF and COG, nodata
and mask bands, read window by window and reprojected per tile to Web Mercator height tiles.

Per tile, as ``DemTileSource`` does for an in-memory lon/lat raster (demtiles.py):

* the 65 x 65 vertex grid (edge to edge, row 0 = north) is transformed exactly, vertex by vertex,
  from EPSG:3857 into the DEM's CRS (pyproj, ``always_xy``; the plain spherical formula for
  EPSG:4326, so those tiles equal ``DemTileSource``'s), then into fractional pixel coordinates
  through the inverse geotransform (rotated projected rasters work; rotated geographic ones are
  refused);
* heights are sampled **bilinearly** between cell centres of a box-filtered level chosen by zoom
  alone (level k: the mean of 2^k x 2^k cells aligned to the raster origin, the first level whose
  cell is at most the tile's vertex spacing, measured at the DEM's centre), so coarse tiles
  average instead of aliasing and neighbours at one zoom share their border samples exactly;
* levels below ``K`` are read from the file per tile: one windowed read of the tile's footprint
  (GDAL ``average`` decimation for k > 0, which skips nodata / masked cells, so only the blocks
  under the selected tiles are decompressed); levels from ``K`` up are one in-memory copy of the
  whole raster at level K (at most ``memory_cells`` cells, 2048^2 by default: a small DEM is read
  whole at level 0), built on first need;
* nodata: the mask band (nodata value, internal mask, alpha, NaN) gives a coverage fraction per
  level cell; heights under it are filled by push-pull (``fill_nodata``) over the window read
  (over the whole level for the in-memory levels), and the tile's ``valid`` mask is coverage >= 0.5
  bilinearly, as in demtiles.py.  Where fill is involved, neighbouring file-read tiles may disagree
  on filled (invalid) border samples; valid samples never do.

The file side (opening, checking, ``RasterInfo``, windowed reads) is ``rasterfile.py``; the test
DEM writer ``write_smooth_dem`` is ``smoothdem.py`` (both re-exported here).
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np

from shaderkit.renderer.errors import DemFormatError, NoDataTileError, UsageError

from .demtiles import DemTileSource, bilinear_window, fill_nodata
from .geo import (
    EARTH_RADIUS,
    ORIGIN_SHIFT,
    Bounds,
    TileId,
    lonlat_to_mercator,
    mercator_bounds_of_lonlat,
    mercator_to_lonlat,
    tile_bounds,
    tile_vertex_grid,
    tile_width,
)
from .heights import MAX_HEIGHT, TILE_SIZE, encode_heights
from .lru import LRUCache
from .rasterfile import (
    RASTER_SUFFIXES,
    RasterInfo,
    RasterReader,
    check_dataset,
    check_dem_path,
    describe_path,
    lonlat_bounds,
    open_dataset,
)
from .smoothdem import smooth_heights, write_smooth_dem
from .tiledata import TileData

RESAMPLING = "bilinear"  # between cell centres of the box-filtered level (stated, tested)
MEMORY_CELLS = 2048 * 2048
_VALID_THRESHOLD = 0.5
_EXTRA_ZOOM = 2
_MARGIN = 2  # level cells read beyond the bilinear footprint (context for the fill)


class _MemoryLevels:
    """Levels K.. of the whole raster in memory: filled means and coverage (as demtiles._Pyramid)."""

    def __init__(self, heights: np.ndarray, coverage: np.ndarray, base_level: int, name: str):
        if np.isnan(heights).all():
            raise DemFormatError(name, "every cell is nodata")
        from .demtiles import _blocks as blocks
        from .demtiles import _pad_even as pad_even

        self.base = base_level
        self.mean = [fill_nodata(heights)]
        self.coverage = [coverage]
        while max(self.mean[-1].shape) > 1:
            self.mean.append(blocks(pad_even(self.mean[-1])).mean(axis=(1, 3), dtype=np.float64)
                             .astype(np.float32))
            self.coverage.append(blocks(pad_even(self.coverage[-1], 0.0)).mean(axis=(1, 3)))

    @property
    def top(self) -> int:
        return self.base + len(self.mean) - 1


class RasterTileSource(DemTileSource):
    """A DEM file read through rasterio as a lazy, LRU-cached source of Web Mercator height tiles.

    The tile-source interface of ``DemTileSource`` (``fetch``, ``height_tile``, ``height_range``,
    ``coverage``, ``max_zoom``, ``name``, ``close``); ``dem`` is a ``RasterInfo``.
    ``height_range`` is the generated tile's own range (a windowed read, cached for ``fetch``).
    """

    def __init__(self, path, *, max_zoom: int | None = None, cache_size: int = 512,
                 memory_cells: int = MEMORY_CELLS, band: int = 1):
        path = check_dem_path(path)
        ds = open_dataset(str(path))
        try:
            check_dataset(ds, path)
            if not 1 <= band <= ds.count:
                raise UsageError(f"{path}: band {band} does not exist (the raster has {ds.count})")
            self._setup(ds, path, band, memory_cells)
        finally:
            ds.close()
        self.native_zoom = _native_zoom(self.dem)
        self.max_zoom = min(18, self.native_zoom + _EXTRA_ZOOM) if max_zoom is None else int(max_zoom)
        if not 0 <= self.max_zoom <= 30:
            raise UsageError(f"max_zoom must be 0..30, got {max_zoom}")
        self._cache: LRUCache[TileId, TileData] = LRUCache(cache_size)
        self._memory: _MemoryLevels | None = None
        self._lock = threading.Lock()
        self._pyramid = None  # DemTileSource's attribute: nothing built before the first tile
        self.reads = 0  # windowed reads from the file (tests, benchmarks)

    def _setup(self, ds, path: Path, band: int, memory_cells: int) -> None:
        from pyproj import CRS, Transformer

        self.path = str(path)
        self.band = band
        self.rows, self.cols = ds.height, ds.width
        self.transform = ds.transform
        self.inverse = ~ds.transform
        crs = CRS.from_user_input(ds.crs.to_wkt())
        epsg = crs.to_epsg()
        self.crs_name = f"EPSG:{epsg}" if epsg else crs.name
        self.geographic_wgs84 = epsg == 4326
        self._to_dem = None if self.geographic_wgs84 else \
            Transformer.from_crs("EPSG:3857", crs, always_xy=True)
        bounds = lonlat_bounds(ds)
        if not (-90.0 <= bounds.ymin < bounds.ymax <= 90.0):
            raise DemFormatError(path, f"bounds {tuple(round(v, 6) for v in bounds)} are not on the earth")
        self.coverage = mercator_bounds_of_lonlat(bounds)
        # the base level kept in memory: the first whose whole raster fits memory_cells
        k = 0
        while math.ceil(self.rows / (1 << k)) * math.ceil(self.cols / (1 << k)) > memory_cells:
            k += 1
        self.memory_level = k
        self._reader = RasterReader(self.path, band)
        self._scale = self._pixels_per_mercator_metre(bounds)
        self.dem = RasterInfo(name=path.name, path=self.path, crs=self.crs_name, shape=(self.rows, self.cols),
                              bounds=bounds, cell_m=self._cell_m(bounds, crs), nodata=ds.nodata,
                              driver=ds.driver)
        self.name = f"DEM {path.name}"

    def _pixels_per_mercator_metre(self, bounds: Bounds) -> float:
        """Source pixels per Mercator metre eastwards at the DEM's centre (the level choice)."""
        if self.geographic_wgs84:
            return (180.0 / ORIGIN_SHIFT) / self.transform.a
        lon_c, lat_c = 0.5 * (bounds.xmin + bounds.xmax), 0.5 * (bounds.ymin + bounds.ymax)
        x, y = (float(v) for v in lonlat_to_mercator(lon_c, lat_c))
        step = 10.0
        cols, rows = self._pixels(np.array([x, x + step]), np.array([y, y]))
        return float(math.hypot(cols[1] - cols[0], rows[1] - rows[0]) / step)

    def _cell_m(self, bounds: Bounds, crs) -> float:
        """Ground metres of a cell's smaller side (as demtiles.native_zoom for lon/lat)."""
        t = self.transform
        sx, sy = math.hypot(t.a, t.d), math.hypot(t.b, t.e)
        if crs.is_geographic:
            lat_c = math.radians(0.5 * (bounds.ymin + bounds.ymax))
            return EARTH_RADIUS * min(math.radians(sy), math.radians(sx) * math.cos(lat_c))
        factor = crs.axis_info[0].unit_conversion_factor if crs.axis_info else 1.0
        return min(sx, sy) * factor

    def _pixels(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mercator metres -> fractional (col, row) of full-resolution pixel edges."""
        t = self.transform
        if self.geographic_wgs84:
            lon, lat = mercator_to_lonlat(xs, ys)
            return (lon - t.c) / t.a, (lat - t.f) / t.e
        x, y = self._to_dem.transform(np.asarray(xs, np.float64), np.asarray(ys, np.float64))
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        if t.b == 0.0 and t.d == 0.0:
            return (x - t.c) / t.a, (y - t.f) / t.e
        inv = self.inverse
        return inv.a * x + inv.b * y + inv.c, inv.d * x + inv.e * y + inv.f

    # -- levels ---------------------------------------------------------------------------------
    def _sampling_level(self, z: int) -> int:
        spacing = tile_width(z) / (TILE_SIZE - 1) * self._scale  # source cells per vertex step
        level = int(math.floor(math.log2(spacing))) if spacing >= 1.0 else 0
        return max(level, 0)

    def _levels(self):
        with self._lock:
            if self._memory is None:
                k = self.memory_level
                n_r, n_c = math.ceil(self.rows / (1 << k)), math.ceil(self.cols / (1 << k))
                heights, coverage = self._reader.read(k, 0, n_r, 0, n_c)
                self.reads += 1
                self._memory = _MemoryLevels(heights, coverage, k, self.path)
                self._pyramid = self._memory
            return self._memory

    def _level_dims(self, level: int) -> tuple[int, int]:
        f = 1 << level
        return math.ceil(self.rows / f), math.ceil(self.cols / f)

    # -- tiles ------------------------------------------------------------------------------------
    def _overlaps(self, tile: TileId) -> bool:
        return tile_bounds(tile).intersects(self.coverage)

    def height_tile(self, tile: TileId) -> TileData:
        """Generate (uncached) the tile; NoDataTileError when no sample rests on real data."""
        tile = TileId(*tile).validated()
        if not self._overlaps(tile):
            raise NoDataTileError(tile, self.name)
        level = self._sampling_level(tile.z)
        xs, ys = tile_vertex_grid(tile, TILE_SIZE)
        pc, pr = self._pixels(xs, ys)
        if not (np.isfinite(pc).all() and np.isfinite(pr).all()):
            raise NoDataTileError(tile, self.name)  # outside the projection's domain
        memory = self._levels() if level >= self.memory_level else None
        if memory is not None:
            level = min(level, memory.top)
        scale = float(1 << level)
        cols = pc / scale - 0.5
        rows = pr / scale - 0.5
        n_r, n_c = self._level_dims(level)
        if memory is not None:
            i = level - memory.base
            mean, cov = memory.mean[i], memory.coverage[i]
            n_r, n_c = mean.shape
            off_r = off_c = 0
        else:
            r_lo = max(int(math.floor(float(np.min(rows)))) - _MARGIN, 0)
            r_hi = min(int(math.floor(float(np.max(rows)))) + 2 + _MARGIN, n_r)
            c_lo = max(int(math.floor(float(np.min(cols)))) - _MARGIN, 0)
            c_hi = min(int(math.floor(float(np.max(cols)))) + 2 + _MARGIN, n_c)
            if r_lo >= n_r or c_lo >= n_c or r_hi <= 0 or c_hi <= 0 or r_hi <= r_lo or c_hi <= c_lo:
                raise NoDataTileError(tile, self.name)
            raw, cov = self._reader.read(level, r_lo, r_hi, c_lo, c_hi)
            self.reads += 1
            if np.isnan(raw).all():
                raise NoDataTileError(tile, self.name)
            mean = fill_nodata(raw)
            off_r, off_c = r_lo, c_lo
        heights = bilinear_window(mean, off_r, off_c, n_r, n_c, rows, cols)
        # coverage: zero outside the raster, as demtiles pads it
        pad_top, pad_left = (1 if off_r == 0 else 0), (1 if off_c == 0 else 0)
        pad_bottom = 1 if off_r + cov.shape[0] >= n_r else 0
        pad_right = 1 if off_c + cov.shape[1] >= n_c else 0
        padded = np.pad(cov, ((pad_top, pad_bottom), (pad_left, pad_right)))
        coverage = bilinear_window(padded, off_r + 1 - pad_top, off_c + 1 - pad_left, n_r + 2, n_c + 2,
                           rows + 1.0, cols + 1.0)
        valid = coverage >= _VALID_THRESHOLD
        if not valid.any():
            raise NoDataTileError(tile, self.name)
        return TileData(tile, encode_heights(heights), None, None if valid.all() else valid)

    def height_range(self, tile: TileId) -> tuple[float, float] | None:
        """(min, max) metres of the tile as generated (cached for ``fetch``); None = no data."""
        if not self._overlaps(tile):
            return None
        data = self.fetch(tile)
        if data.empty:
            return None
        h = data.heights_m()
        step = 1.0 / 16.0
        return max(float(h.min()) - step, 0.0), min(float(h.max()) + step, MAX_HEIGHT)

    def close(self) -> None:
        self._cache.clear()
        self._reader.close()


def _native_zoom(info: RasterInfo) -> int:
    """The first zoom whose vertex spacing on the ground is no coarser than the DEM's cells."""
    lat_c = math.radians(0.5 * (info.north + info.south))
    ratio = 2.0 * ORIGIN_SHIFT * math.cos(lat_c) / ((TILE_SIZE - 1) * info.cell_m)
    return int(min(max(math.ceil(math.log2(ratio)), 0), 30))


def open_raster_dem(path, **kwargs) -> RasterTileSource:
    """A DEM file (GeoTIFF, COG or any raster GDAL reads, any CRS) as a tile source."""
    return RasterTileSource(path, **kwargs)


__all__ = [
    "EARTH_RADIUS",
    "MEMORY_CELLS",
    "RASTER_SUFFIXES",
    "RESAMPLING",
    "RasterInfo",
    "RasterTileSource",
    "check_dem_path",
    "describe_path",
    "open_raster_dem",
    "smooth_heights",
    "write_smooth_dem",
]
