"""A DEM file through rasterio (GDAL): what a path is (``describe_path``, ``check_dem_path``),
opening and checking the dataset (one ``DemFormatError`` / ``DemCrsError`` line per way a file
can fail to be a usable DEM), its facts (``RasterInfo``) and the windowed, box-filtered level
reads (``RasterReader``, one dataset handle per thread).  GDAL's log messages and rasterio's
warnings never reach stderr.
"""

from __future__ import annotations

import logging
import os
import threading
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shaderkit.renderer.errors import DemCrsError, DemFormatError, DemNotFoundError

from .geo import Bounds
from .heights import LEGACY_TILE_SIZE, TILE_SIZE

# GDAL's block cache counts towards the process's memory: bound it before the first open
os.environ.setdefault("GDAL_CACHEMAX", "128")  # MB
# rasterio logs GDAL's CPLE messages; they become exceptions here, never lines on stderr
logging.getLogger("rasterio").addHandler(logging.NullHandler())
logging.getLogger("rasterio").propagate = False

RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".img", ".asc", ".dem", ".hgt", ".bil", ".nc", ".jp2")


def load_rasterio():
    """The rasterio module, or one DemFormatError where it is not installed."""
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


def _bound(side: str) -> property:
    """A side of ``bounds`` (degrees) by its compass name."""
    return property(lambda self: getattr(self.bounds, side))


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

    west = _bound("xmin")
    east = _bound("xmax")
    south = _bound("ymin")
    north = _bound("ymax")


def open_dataset(path):
    """rasterio dataset, every failure one DemFormatError / DemCrsError."""
    rasterio = load_rasterio()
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


def check_dataset(ds, path):
    """One DemFormatError / DemCrsError where the dataset is not a single-band, geo-referenced DEM."""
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


def lonlat_bounds(ds) -> Bounds:
    """The dataset's footprint as a lon/lat box (degrees)."""
    from rasterio.warp import transform_bounds

    if ds.crs.to_epsg() == 4326:
        b = ds.bounds
        return Bounds(b.left, b.bottom, b.right, b.top)
    w, s, e, n = transform_bounds(ds.crs, "EPSG:4326", *ds.bounds, densify_pts=64)
    return Bounds(w, s, e, n)


class RasterReader:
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
            ds = open_dataset(self.path)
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
