"""DEM readers: GeoTIFF (EPSG:4326) and NPZ rasters, and the embedded default (Jacksboro fault).

A ``DemRaster`` is float32 heights in metres, row 0 = north, NaN = nodata, on a regular
lon/lat grid given by its cell edges.  Readers check what they are given (CRS, geo-referencing,
nodata, sample layout) and say what is wrong; they never guess a CRS.

GeoTIFF is read with Pillow plus its raw tags: ModelPixelScale (33550), ModelTiepoint (33922) or
ModelTransformation (34264), the GeoKeyDirectory (34735/34736/34737) and GDAL_NODATA (42113).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from shaderkit.renderer.errors import (
    DemCrsError,
    DemFormatError,
    DemNotFoundError,
    EmbeddedDemUnavailableError,
)

from .geo import Bounds

SUPPORTED_CRS = ("EPSG:4326",)

_TAG_PIXEL_SCALE = 33550
_TAG_TIEPOINT = 33922
_TAG_TRANSFORMATION = 34264
_TAG_GEOKEYS = 34735
_TAG_GEO_DOUBLES = 34736
_TAG_GEO_ASCII = 34737
_TAG_GDAL_NODATA = 42113
_TAG_SAMPLES_PER_PIXEL = 277

_KEY_MODEL_TYPE = 1024  # 1 projected, 2 geographic, 3 geocentric
_KEY_RASTER_TYPE = 1025  # 1 PixelIsArea, 2 PixelIsPoint
_KEY_GEOGRAPHIC_TYPE = 2048
_KEY_PROJECTED_TYPE = 3072

JACKSBORO_NAME = "jacksboro_fault_dem.npz"


@dataclass(frozen=True)
class DemRaster:
    """Heights (rows, cols) float32 metres, NaN = nodata; cell edges in degrees."""

    heights: np.ndarray
    west: float
    north: float
    cell_lon: float
    cell_lat: float
    name: str
    crs: str = "EPSG:4326"

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights.shape

    @property
    def east(self) -> float:
        return self.west + self.shape[1] * self.cell_lon

    @property
    def south(self) -> float:
        return self.north - self.shape[0] * self.cell_lat

    @property
    def bounds(self) -> Bounds:
        """(west, south, east, north) in degrees, outer cell edges."""
        return Bounds(self.west, self.south, self.east, self.north)

    @property
    def nodata_fraction(self) -> float:
        return float(np.isnan(self.heights).mean())

    def __post_init__(self):
        h = self.heights
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise DemFormatError(self.name, f"DEM must be a 2-D raster of at least 2 x 2, got {h.shape}")
        if not (self.cell_lon > 0 and self.cell_lat > 0):
            raise DemFormatError(self.name, f"cell size must be positive, got {self.cell_lon} x {self.cell_lat}")
        if self.crs not in SUPPORTED_CRS:
            raise DemCrsError(self.name, f"CRS {self.crs} is not supported "
                                         f"(supported: {', '.join(SUPPORTED_CRS)})")
        if not (-90.0 <= self.south < self.north <= 90.0 and -180.0 <= self.west < self.east <= 540.0):
            raise DemFormatError(self.name, f"bounds {tuple(round(v, 6) for v in self.bounds)} are not "
                                            "lon/lat degrees")
        if np.isnan(h).all():
            raise DemFormatError(self.name, "every cell is nodata")


def _nodata_to_nan(values: np.ndarray, nodata: float | None) -> np.ndarray:
    heights = values.astype(np.float32)
    bad = ~np.isfinite(heights)
    if nodata is not None and math.isfinite(nodata):
        bad |= values == nodata
    heights[bad] = np.nan
    return heights


def _geokeys(tags, path) -> dict[int, object]:
    directory = tags.get(_TAG_GEOKEYS)
    if directory is None:
        raise DemCrsError(path, "GeoTIFF has no GeoKeyDirectory: the DEM has no CRS")
    directory = tuple(int(v) for v in directory)
    doubles = tuple(tags.get(_TAG_GEO_DOUBLES, ()))
    ascii_ = str(tags.get(_TAG_GEO_ASCII, ""))
    keys: dict[int, object] = {}
    count = directory[3] if len(directory) >= 4 else 0
    for i in range(count):
        key, location, n, value = directory[4 + 4 * i: 8 + 4 * i]
        if location == 0:
            keys[key] = value
        elif location == _TAG_GEO_DOUBLES:
            keys[key] = doubles[value:value + n]
        elif location == _TAG_GEO_ASCII:
            keys[key] = ascii_[value:value + n].rstrip("|\x00")
    return keys


def _crs_of(keys: dict[int, object], path) -> str:
    model = keys.get(_KEY_MODEL_TYPE)
    if model == 2:
        code = keys.get(_KEY_GEOGRAPHIC_TYPE)
        if code == 4326:
            return "EPSG:4326"
        raise DemCrsError(path, f"geographic CRS EPSG:{code} is not supported (supported: EPSG:4326)")
    if model == 1:
        code = keys.get(_KEY_PROJECTED_TYPE)
        raise DemCrsError(path, f"projected CRS EPSG:{code} is not supported; reproject the DEM to EPSG:4326")
    raise DemCrsError(path, f"GeoTIFF model type {model} has no usable CRS")


def _georeference(tags, keys, path) -> tuple[float, float, float, float]:
    """(west, north, cell_lon, cell_lat) of the outer cell edges."""
    if _TAG_PIXEL_SCALE in tags and _TAG_TIEPOINT in tags:
        sx, sy = (float(v) for v in tuple(tags[_TAG_PIXEL_SCALE])[:2])
        i, j, _k, x, y, _z = (float(v) for v in tuple(tags[_TAG_TIEPOINT])[:6])
        west, north = x - i * sx, y + j * sy
    elif _TAG_TRANSFORMATION in tags:
        m = [float(v) for v in tuple(tags[_TAG_TRANSFORMATION])]
        if m[1] != 0.0 or m[4] != 0.0:
            raise DemFormatError(path, "rotated or sheared rasters are not supported")
        sx, sy, west, north = m[0], -m[5], m[3], m[7]
    else:
        raise DemCrsError(path, "GeoTIFF has neither ModelPixelScale + ModelTiepoint nor "
                                "ModelTransformation: the DEM is not geo-referenced")
    if not (sx > 0 and sy > 0):
        raise DemFormatError(path, f"unsupported pixel scale ({sx}, {sy}): expected north-up, positive")
    if keys.get(_KEY_RASTER_TYPE, 1) == 2:  # PixelIsPoint: the tiepoint is a cell centre
        west, north = west - sx / 2.0, north + sy / 2.0
    return west, north, sx, sy


def read_geotiff(path) -> DemRaster:
    """A single-band GeoTIFF in EPSG:4326 (GDAL_NODATA honoured) -> DemRaster."""
    path = Path(path)
    if not path.is_file():
        raise DemNotFoundError(path)
    try:
        with warnings.catch_warnings():
            # a large DEM the user pointed at is not a decompression bomb
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as image:
                if image.format != "TIFF":
                    raise DemFormatError(path, f"not a TIFF (Pillow reads {image.format})")
                tags = dict(image.tag_v2)
                values = np.asarray(image)
    except (UnidentifiedImageError, Image.DecompressionBombError, OSError, SyntaxError) as err:
        if isinstance(err, DemFormatError):
            raise
        raise DemFormatError(path, f"cannot read the TIFF ({err})") from None
    if int(tags.get(_TAG_SAMPLES_PER_PIXEL, 1)) != 1 or values.ndim != 2:
        raise DemFormatError(path, f"expected one band of heights, got array {values.shape}")
    if values.dtype.kind not in "iuf":
        raise DemFormatError(path, f"unsupported sample type {values.dtype}")
    keys = _geokeys(tags, path)
    crs = _crs_of(keys, path)
    west, north, cell_lon, cell_lat = _georeference(tags, keys, path)
    nodata = tags.get(_TAG_GDAL_NODATA)
    try:
        nodata = float(str(nodata).strip().rstrip("\x00")) if nodata is not None else None
    except ValueError:
        raise DemFormatError(path, f"GDAL_NODATA {nodata!r} is not a number") from None
    return DemRaster(_nodata_to_nan(values, nodata), west, north, cell_lon, cell_lat,
                     name=path.name, crs=crs)


def _edges(lo: float, hi: float, n: int, step: float | None, axis: str, name: str) -> tuple[float, float]:
    """Outer edges from NPZ bounds that may name cell edges (span n*d) or centres (span (n-1)*d)."""
    if step is None:
        return lo, hi
    span = hi - lo
    if math.isclose(span, n * step, rel_tol=1e-6):
        return lo, hi
    if math.isclose(span, (n - 1) * step, rel_tol=1e-6):
        return lo - step / 2.0, hi + step / 2.0
    raise DemFormatError(name, f"{axis} bounds span {span:.9g}, matching neither {n} cells nor {n} "
                               f"centres of {step:.9g}")


def read_npz(path, *, crs: str | None = None, swapped_y_keys: bool = False,
             nodata: float | None = None) -> DemRaster:
    """An NPZ with ``elevation`` (rows, cols; row 0 = north) and ``xmin xmax ymin ymax`` in degrees.

    Optional keys: ``dx``, ``dy`` (cell sizes, used to check the bounds), ``crs``, ``nodata``.
    NPZ carries no CRS by convention: give ``crs=`` or store a ``crs`` key, else DemCrsError.
    ``swapped_y_keys=True`` accepts a file whose ``ymin`` and ``ymax`` are exchanged (matplotlib's
    sample DEM); without it ``ymin > ymax`` is an error.
    """
    path = Path(path)
    if not path.is_file():
        raise DemNotFoundError(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError) as err:
        raise DemFormatError(path, f"cannot read the NPZ ({err})") from None
    return dem_from_arrays(arrays, name=path.name, crs=crs, swapped_y_keys=swapped_y_keys, nodata=nodata)


def dem_from_arrays(arrays: dict, *, name: str, crs: str | None = None, swapped_y_keys: bool = False,
                    nodata: float | None = None) -> DemRaster:
    missing = [k for k in ("elevation", "xmin", "xmax", "ymin", "ymax") if k not in arrays]
    if missing:
        raise DemFormatError(name, f"NPZ lacks key(s) {', '.join(missing)}")
    crs = crs or (str(arrays["crs"]) if "crs" in arrays else None)
    if crs is None:
        raise DemCrsError(name, "NPZ has no 'crs' key and no crs= was given: the DEM has no CRS")
    values = np.asarray(arrays["elevation"])
    if values.ndim != 2 or values.dtype.kind not in "iuf":
        raise DemFormatError(name, f"'elevation' must be a 2-D numeric array, got {values.dtype} {values.shape}")
    xmin, xmax, ymin, ymax = (float(arrays[k]) for k in ("xmin", "xmax", "ymin", "ymax"))
    if ymin > ymax:
        if not swapped_y_keys:
            raise DemFormatError(name, f"ymin {ymin} > ymax {ymax} (swapped keys? pass swapped_y_keys=True)")
        ymin, ymax = ymax, ymin
    elif swapped_y_keys:
        raise DemFormatError(name, "swapped_y_keys=True but ymin < ymax: the file is not what the caller expects")
    if xmin >= xmax:
        raise DemFormatError(name, f"xmin {xmin} >= xmax {xmax}")
    rows, cols = values.shape
    dx = float(arrays["dx"]) if "dx" in arrays else None
    dy = float(arrays["dy"]) if "dy" in arrays else None
    west, east = _edges(xmin, xmax, cols, dx, "x", name)
    south, north = _edges(ymin, ymax, rows, dy, "y", name)
    if nodata is None and "nodata" in arrays:
        nodata = float(arrays["nodata"])
    return DemRaster(_nodata_to_nan(values, nodata), west, north, (east - west) / cols,
                     (north - south) / rows, name=name, crs=crs)


def jacksboro_path() -> Path:
    try:
        from matplotlib import cbook
    except ImportError:
        raise EmbeddedDemUnavailableError(
            "the embedded default DEM (jacksboro_fault_dem.npz) ships with matplotlib, "
            "which is not installed (pip install matplotlib)") from None
    return Path(cbook.get_sample_data(JACKSBORO_NAME, asfileobj=False))


def load_jacksboro() -> DemRaster:
    """The embedded default: matplotlib's Jacksboro fault DEM (344 x 403 int16 m, 3 arc-seconds).

    The file's ``ymin`` (36.7329) and ``ymax`` (36.4462) are exchanged; the extents are cell
    edges (403 * dx and 344 * dy).  Row 0 is north: matplotlib's own example draws it with
    imshow's default origin, and Pine Mountain (a NE-SW ridge) then runs north-east from the
    NW-SE Jacksboro fault as it does on the ground.  The swap is checked, not assumed: a
    corrected file (ymin < ymax) is read without swapping.
    """
    path = jacksboro_path()
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    swapped = float(arrays["ymin"]) > float(arrays["ymax"])
    # no CRS in the file: dx = dy = 1/1200 deg and bounds in Tennessee degrees identify lon/lat WGS 84
    return dem_from_arrays(arrays, name=JACKSBORO_NAME, crs="EPSG:4326", swapped_y_keys=swapped)


def open_dem(path) -> DemRaster:
    """By suffix: ``.tif``/``.tiff`` -> GeoTIFF, ``.npz`` -> NPZ (needs a ``crs`` key)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return read_geotiff(path)
    if suffix == ".npz":
        return read_npz(path)
    if not path.exists():
        raise DemNotFoundError(path)
    raise DemFormatError(path, "unknown DEM type (expected .tif, .tiff or .npz)")
