"""Web Mercator (EPSG:3857) world space and the TMS tile grid (REFERENCE.md section 1).

World space: metres, x east, y north, z up; heights are stored in world z as ``alt / cos(lat)``
(the Mercator scale at that latitude), so slopes keep their true angle.  Tile ids are TMS
(y = 0 in the south); XYZ ids (y = 0 in the north) convert with ``y_xyz = 2^z - 1 - y``.
All functions take scalars or numpy arrays and compute in float64.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from shaderkit.renderer.errors import UsageError

EARTH_RADIUS = 6378137.0
ORIGIN_SHIFT = math.pi * EARTH_RADIUS  # O = 20037508.342789244, half the world width
MAX_LATITUDE = math.degrees(2.0 * math.atan(math.exp(math.pi)) - math.pi / 2.0)  # 85.0511...
MAX_ZOOM = 30  # 2^30 tiles per axis still fit comfortably in int64 and float64 corners


class Bounds(NamedTuple):
    """An axis-aligned rectangle (Mercator metres or degrees, as the producer says)."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @property
    def width(self) -> float:
        return self.xmax - self.xmin

    @property
    def height(self) -> float:
        return self.ymax - self.ymin

    def intersects(self, other: "Bounds") -> bool:
        return (self.xmin < other.xmax and other.xmin < self.xmax
                and self.ymin < other.ymax and other.ymin < self.ymax)


class TileId(NamedTuple):
    """A TMS tile: zoom ``z``, column ``x`` (from the west), row ``y`` (from the south)."""

    z: int
    x: int
    y: int

    def __str__(self) -> str:
        return f"{self.z}/{self.x}/{self.y}"

    @classmethod
    def from_xyz(cls, z: int, x: int, y_xyz: int) -> "TileId":
        return cls(z, x, (1 << z) - 1 - y_xyz).validated()

    @classmethod
    def parse(cls, text: str) -> "TileId":
        """``"z/x/y"`` (TMS) -> TileId."""
        try:
            z, x, y = (int(part) for part in text.strip().split("/"))
        except ValueError:
            raise UsageError(f"tile id {text!r} is not 'z/x/y' with integers") from None
        return cls(z, x, y).validated()

    def validated(self) -> "TileId":
        if not 0 <= self.z <= MAX_ZOOM:
            raise UsageError(f"tile {self}: zoom must be 0..{MAX_ZOOM}")
        n = 1 << self.z
        if not (0 <= self.x < n and 0 <= self.y < n):
            raise UsageError(f"tile {self}: x and y must be 0..{n - 1} at zoom {self.z}")
        return self

    @property
    def y_xyz(self) -> int:
        return (1 << self.z) - 1 - self.y

    def parent(self) -> "TileId":
        if self.z == 0:
            raise UsageError("the root tile 0/0/0 has no parent")
        return TileId(self.z - 1, self.x >> 1, self.y >> 1)

    def children(self) -> tuple["TileId", "TileId", "TileId", "TileId"]:
        """South-west, south-east, north-west, north-east."""
        z, x, y = self.z + 1, self.x * 2, self.y * 2
        return (TileId(z, x, y), TileId(z, x + 1, y), TileId(z, x, y + 1), TileId(z, x + 1, y + 1))


def lonlat_to_mercator(lon, lat):
    """Degrees -> Mercator metres (x, y).  Latitudes beyond +-85.0511 give |y| > O."""
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    x = (lon + 180.0) * (ORIGIN_SHIFT / 180.0) - ORIGIN_SHIFT
    y = ORIGIN_SHIFT * np.log(np.tan(math.pi / 4.0 + np.radians(lat) / 2.0)) / math.pi
    return x, y


def mercator_to_lonlat(x, y):
    """Mercator metres -> degrees (lon, lat)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    lon = (x + ORIGIN_SHIFT) / (ORIGIN_SHIFT / 180.0) - 180.0
    lat = np.degrees(2.0 * (np.arctan(np.exp(y * math.pi / ORIGIN_SHIFT)) - math.pi / 4.0))
    return lon, lat


def latitude_of_y(y):
    return mercator_to_lonlat(0.0, y)[1]


def height_scale(lat):
    """World z units per metre of altitude at ``lat`` degrees: 1 / cos(lat)."""
    return 1.0 / np.abs(np.cos(np.radians(np.asarray(lat, dtype=np.float64))))


def lat_lon_alt_to_world(lat, lon, alt):
    """(lat, lon, alt metres) -> world (x, y, z) with z = alt / cos(lat); stacked on the last axis."""
    x, y = lonlat_to_mercator(lon, lat)
    z = np.asarray(alt, dtype=np.float64) * height_scale(lat)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def world_to_lat_lon_alt(world):
    """World (..., 3) -> (..., 3) of (lat, lon, alt metres), alt = z * cos(lat)."""
    world = np.asarray(world, dtype=np.float64)
    lon, lat = mercator_to_lonlat(world[..., 0], world[..., 1])
    alt = world[..., 2] / height_scale(lat)
    return np.stack([lat, lon, alt], axis=-1)


def tile_width(z: int) -> float:
    """Width (= height) of a tile at zoom ``z`` in Mercator metres."""
    return 2.0 * ORIGIN_SHIFT / (1 << z)


def tile_bounds(tile: TileId) -> Bounds:
    w = tile_width(tile.z)
    xmin = -ORIGIN_SHIFT + tile.x * w
    ymin = -ORIGIN_SHIFT + tile.y * w
    return Bounds(xmin, ymin, xmin + w, ymin + w)


def tile_lonlat_bounds(tile: TileId) -> Bounds:
    """(west, south, east, north) in degrees."""
    b = tile_bounds(tile)
    west, south = mercator_to_lonlat(b.xmin, b.ymin)
    east, north = mercator_to_lonlat(b.xmax, b.ymax)
    return Bounds(float(west), float(south), float(east), float(north))


def tile_for_world(x: float, y: float, z: int) -> TileId:
    """The TMS tile at zoom ``z`` containing Mercator point (x, y); edges clamp into the grid."""
    n = 1 << z
    w = tile_width(z)
    tx = min(max(int(math.floor((x + ORIGIN_SHIFT) / w)), 0), n - 1)
    ty = min(max(int(math.floor((y + ORIGIN_SHIFT) / w)), 0), n - 1)
    return TileId(z, tx, ty)


def tile_for_lonlat(lon: float, lat: float, z: int) -> TileId:
    x, y = lonlat_to_mercator(lon, lat)
    return tile_for_world(float(x), float(y), z)


def tile_vertex_grid(tile: TileId, size: int = 65):
    """Mercator (x, y) of a ``size`` x ``size`` vertex grid spanning the tile edge to edge.

    Row 0 is the north edge, column 0 the west edge (the height PNG's pixel order); with 65
    samples the last row/column is shared with the neighbouring tiles.
    """
    # from global integer vertex indices, so neighbours compute their shared border bit-identically
    cells = size - 1
    step = tile_width(tile.z) / cells
    i = np.arange(size, dtype=np.float64)
    xs = -ORIGIN_SHIFT + (tile.x * cells + i) * step
    ys = -ORIGIN_SHIFT + ((tile.y + 1) * cells - i) * step
    return np.meshgrid(xs, ys)


def mercator_bounds_of_lonlat(bounds: Bounds) -> Bounds:
    """Degree bounds -> Mercator bounds, latitudes clamped to the Mercator square."""
    south = max(bounds.ymin, -MAX_LATITUDE)
    north = min(bounds.ymax, MAX_LATITUDE)
    x0, y0 = lonlat_to_mercator(bounds.xmin, south)
    x1, y1 = lonlat_to_mercator(bounds.xmax, north)
    return Bounds(float(x0), float(y0), float(x1), float(y1))
