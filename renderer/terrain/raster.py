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

Every way a file can fail to be a usable DEM is one ``DemFormatError`` / ``DemCrsError`` line
(``describe_path`` tells a folder, a height tile and a raster apart); GDAL's log messages and
rasterio's warnings never reach stderr.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shaderkit.renderer.errors import (
    DemCrsError,
    DemFormatError,
    DemNotFoundError,
    NoDataTileError,
    UsageError,
)

from .demtiles import DemTileSource, fill_nodata
from .geo import (
    EARTH_RADIUS,
    ORIGIN_SHIFT,
    Bounds,
    TileId,
    mercator_bounds_of_lonlat,
    mercator_to_lonlat,
    tile_bounds,
    tile_vertex_grid,
    tile_width,
)
from .heights import LEGACY_TILE_SIZE, MAX_HEIGHT, TILE_SIZE, encode_heights
from .lru import LRUCache
from .tiledata import TileData

# GDAL's block cache counts towards the process's memory: bound it before the first open
os.environ.setdefault("GDAL_CACHEMAX", "128")  # MB
# rasterio logs GDAL's CPLE messages; they become exceptions here, never lines on stderr
logging.getLogger("rasterio").addHandler(logging.NullHandler())
logging.getLogger("rasterio").propagate = False

RESAMPLING = "bilinear"  # between cell centres of the box-filtered level (stated, tested)
MEMORY_CELLS = 2048 * 2048
_VALID_THRESHOLD = 0.5
_EXTRA_ZOOM = 2
_MARGIN = 2  # level cells read beyond the bilinear footprint (context for the fill)
RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".img", ".asc", ".dem", ".hgt", ".bil", ".nc", ".jp2")


def _rasterio():
    try:
        import rasterio
    except ImportError:  # pragma: no cover - a dependency in pyproject.toml
        raise DemFormatError("rasterio", "reading this DEM needs rasterio (pip install rasterio pyproj)") \
            from None
    return rasterio


def describe_path(path) -> str:
    """'missing', 'directory', 'tile' (a 64/65 px PNG height tile), 'npz' or 'raster'."""
    path = Path(path)
    if not path.exists():
        return "missing"
    if path.is_dir():
        return "directory"
    if path.suffix.lower() == ".npz":
        return "npz"
    try:
        with open(path, "rb") as fh:
            head = fh.read(32)
    except OSError:
        return "raster"
    if head.startswith(b"\x89PNG\r\n\x1a\n") and len(head) >= 24:
        w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        if w == h and w in (TILE_SIZE, LEGACY_TILE_SIZE):
            return "tile"
    return "raster"


def check_dem_path(path) -> Path:
    """The DEM path, or one clear error for a missing file, a folder or a height tile."""
    kind = describe_path(path)
    path = Path(path)
    if kind == "missing":
        raise DemNotFoundError(path)
    if kind == "directory":
        raise DemFormatError(path, "is a directory, not a DEM file (a tile folder? use --tiles DIR)")
    if kind == "tile":
        raise DemFormatError(path, "this is a tile (a 65 x 65 height PNG), not a DEM; use --tiles "
                                   "with the folder of its {z}/{x}/{y}.png tree")
    return path


@dataclass(frozen=True)
class RasterInfo:
    """What the renderer and the error messages need to know about the opened DEM."""

    name: str
    path: str
    crs: str
    shape: tuple[int, int]  # rows, cols
    bounds: Bounds  # lon/lat degrees (west, south, east, north), the raster's footprint's box
    cell_m: float  # ground size of a cell at the centre, metres (the smaller axis)
    nodata: float | None
    driver: str

    @property
    def west(self) -> float:
        return self.bounds.xmin

    @property
    def east(self) -> float:
        return self.bounds.xmax

    @property
    def south(self) -> float:
        return self.bounds.ymin

    @property
    def north(self) -> float:
        return self.bounds.ymax


def _open(path):
    """rasterio dataset, every failure one DemFormatError / DemCrsError."""
    rasterio = _rasterio()
    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", NotGeoreferencedWarning)
            warnings.simplefilter("ignore", UserWarning)
            return rasterio.open(path)
    except NotGeoreferencedWarning:
        raise DemCrsError(path, "the raster is not geo-referenced (no geotransform, no CRS)") from None
    except RasterioIOError as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        if "not recognized as" in text or "not a supported file format" in text:
            raise DemFormatError(path, "not a raster GDAL can read (not a GeoTIFF, COG or other DEM format)") \
                from None
        raise DemFormatError(path, f"cannot read the raster ({text})") from None
    except Exception as err:  # rasterio raises a few types of its own
        raise DemFormatError(path, f"cannot read the raster ({err})") from None


def _check_dataset(ds, path):
    if ds.count < 1:
        raise DemFormatError(path, "the raster has no band")
    if ds.count > 1 and ds.colorinterp[0].name in ("red", "palette"):
        raise DemFormatError(path, f"{ds.count} colour bands: an image, not heights (a DEM has one band)")
    if ds.dtypes[0] not in ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64",
                            "int64", "uint64"):
        raise DemFormatError(path, f"unsupported sample type {ds.dtypes[0]}")
    if ds.crs is None:
        gcps, _ = ds.gcps
        what = "ground control points but no CRS" if gcps else "no CRS"
        raise DemCrsError(path, f"the DEM has {what}: assign one (gdal_edit.py -a_srs EPSG:...)")
    t = ds.transform
    if t.is_identity:
        raise DemCrsError(path, "the raster is not geo-referenced (identity geotransform)")
    if ds.crs.is_geographic and (t.b != 0.0 or t.d != 0.0):
        raise DemFormatError(path, "a geographic CRS with a rotated or sheared geotransform is not "
                                   "supported: warp it north-up first (gdalwarp)")
    if t.a * t.e - t.b * t.d == 0.0:
        raise DemFormatError(path, "degenerate geotransform (zero cell size)")
    if ds.width < 2 or ds.height < 2:
        raise DemFormatError(path, f"DEM must be at least 2 x 2 cells, got {ds.width} x {ds.height}")


def _lonlat_bounds(ds) -> Bounds:
    from rasterio.warp import transform_bounds

    if ds.crs.to_epsg() == 4326:
        b = ds.bounds
        return Bounds(b.left, b.bottom, b.right, b.top)
    w, s, e, n = transform_bounds(ds.crs, "EPSG:4326", *ds.bounds, densify_pts=64)
    return Bounds(w, s, e, n)


class _Reader:
    """Per-thread dataset handles (a GDAL dataset is not thread safe) and the level reads."""

    def __init__(self, path: str, band: int = 1):
        self.path = path
        self.band = band
        self._local = threading.local()
        self._all: list = []
        self._lock = threading.Lock()

    def ds(self):
        ds = getattr(self._local, "ds", None)
        if ds is None:
            ds = _open(self.path)
            self._local.ds = ds
            with self._lock:
                self._all.append(ds)
        return ds

    def read(self, level: int, r0: int, r1: int, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        """Level-k cells [r0, r1) x [c0, c1) (clipped to the level grid by the caller):
        (mean height float32, NaN where no valid cell; coverage fraction float32)."""
        from rasterio.enums import Resampling
        from rasterio.windows import Window

        ds = self.ds()
        f = 1 << level
        rows, cols = ds.height, ds.width
        heights = np.empty((r1 - r0, c1 - c0), np.float32)
        coverage = np.empty((r1 - r0, c1 - c0), np.float32)
        # integer decimation only: the interior part, then the partial last level row / column
        r_split = [(r0, r1)]
        if r1 * f > rows:
            r_split = [(r0, r1 - 1), (r1 - 1, r1)] if r1 - 1 > r0 else [(r0, r1)]
        c_split = [(c0, c1)]
        if c1 * f > cols:
            c_split = [(c0, c1 - 1), (c1 - 1, c1)] if c1 - 1 > c0 else [(c0, c1)]
        for a, b in r_split:
            for c, d in c_split:
                y0, y1 = a * f, min(b * f, rows)
                x0, x1 = c * f, min(d * f, cols)
                window = Window(x0, y0, x1 - x0, y1 - y0)
                shape = (b - a, d - c)
                resampling = Resampling.nearest if f == 1 else Resampling.average
                values = ds.read(self.band, window=window, out_shape=shape, resampling=resampling,
                                 masked=False)
                mask = ds.read_masks(self.band, window=window, out_shape=shape, resampling=resampling)
                cov = mask.astype(np.float32) / np.float32(255.0)
                vals = values.astype(np.float32)
                vals[(cov <= 0.0) | ~np.isfinite(vals)] = np.nan
                heights[a - r0:b - r0, c - c0:d - c0] = vals
                coverage[a - r0:b - r0, c - c0:d - c0] = cov
        return heights, coverage

    def close(self):
        with self._lock:
            for ds in self._all:
                try:
                    ds.close()
                except Exception:  # pragma: no cover
                    pass
            self._all.clear()
        self._local = threading.local()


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


def _sample(level: np.ndarray, off_r: int, off_c: int, n_r: int, n_c: int,
            rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """demtiles._bilinear on a window at (off_r, off_c) of a level of n_r x n_c cells."""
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


class RasterTileSource(DemTileSource):
    """A DEM file read through rasterio as a lazy, LRU-cached source of Web Mercator height tiles.

    The tile-source interface of ``DemTileSource`` (``fetch``, ``height_tile``, ``height_range``,
    ``coverage``, ``max_zoom``, ``name``, ``close``); ``dem`` is a ``RasterInfo``.
    ``height_range`` is the generated tile's own range (a windowed read, cached for ``fetch``).
    """

    def __init__(self, path, *, max_zoom: int | None = None, cache_size: int = 512,
                 memory_cells: int = MEMORY_CELLS, band: int = 1):
        path = check_dem_path(path)
        ds = _open(str(path))
        try:
            _check_dataset(ds, path)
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
        bounds = _lonlat_bounds(ds)
        if not (-90.0 <= bounds.ymin < bounds.ymax <= 90.0):
            raise DemFormatError(path, f"bounds {tuple(round(v, 6) for v in bounds)} are not on the earth")
        self.coverage = mercator_bounds_of_lonlat(bounds)
        # the base level kept in memory: the first whose whole raster fits memory_cells
        k = 0
        while math.ceil(self.rows / (1 << k)) * math.ceil(self.cols / (1 << k)) > memory_cells:
            k += 1
        self.memory_level = k
        self._reader = _Reader(self.path, band)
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
        from .geo import lonlat_to_mercator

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
        heights = _sample(mean, off_r, off_c, n_r, n_c, rows, cols)
        # coverage: zero outside the raster, as demtiles pads it
        pad_top, pad_left = (1 if off_r == 0 else 0), (1 if off_c == 0 else 0)
        pad_bottom = 1 if off_r + cov.shape[0] >= n_r else 0
        pad_right = 1 if off_c + cov.shape[1] >= n_c else 0
        padded = np.pad(cov, ((pad_top, pad_bottom), (pad_left, pad_right)))
        coverage = _sample(padded, off_r + 1 - pad_top, off_c + 1 - pad_left, n_r + 2, n_c + 2,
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


def smooth_heights(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A smooth test terrain (metres, 300..3300) of projected coordinates in metres."""
    return (1800.0 + 700.0 * np.sin(x / 9000.0) * np.cos(y / 11000.0)
            + 500.0 * np.sin((x + y) / 23000.0) + 300.0 * np.cos(x / 3100.0 - y / 4700.0)).astype(np.float32)


def write_smooth_dem(path, *, size: int = 20000, cell: float = 10.0, crs: str = "EPSG:32633",
                     west: float = 220000.0, north: float = 5320000.0, block: int = 512,
                     compress: str = "deflate") -> Path:
    """A tiled, compressed GeoTIFF of ``smooth_heights``, written block by block (bounded memory):
    the large-DEM case of the tests and ``bench tiles``.  Default: 20,000^2 cells of 10 m in UTM 33N
    (200 x 200 km around Grossglockner)."""
    rasterio = _rasterio()
    from affine import Affine
    from rasterio.windows import Window

    path = Path(path)
    profile = dict(driver="GTiff", width=size, height=size, count=1, dtype="float32", crs=crs,
                   transform=Affine(cell, 0.0, west, 0.0, -cell, north), tiled=True, blockxsize=block,
                   blockysize=block, compress=compress, predictor=3, nodata=-9999.0, BIGTIFF="IF_SAFER")
    with rasterio.open(path, "w", **profile) as dst:
        for r in range(0, size, block):
            h = min(block, size - r)
            ys = north - (r + np.arange(h) + 0.5) * cell
            for c in range(0, size, block):
                w = min(block, size - c)
                xs = west + (c + np.arange(w) + 0.5) * cell
                dst.write(smooth_heights(xs[None, :], ys[:, None]), 1, window=Window(c, r, w, h))
    return path


def open_raster_dem(path, **kwargs) -> RasterTileSource:
    """A DEM file (GeoTIFF, COG or any raster GDAL reads, any CRS) as a tile source."""
    return RasterTileSource(path, **kwargs)


__all__ = [
    "EARTH_RADIUS",
    "RESAMPLING",
    "RasterInfo",
    "RasterTileSource",
    "check_dem_path",
    "describe_path",
    "open_raster_dem",
]
