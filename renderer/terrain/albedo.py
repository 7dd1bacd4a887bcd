"""Albedo per tile: the ortho photo where there is one, else a hypsometric tint of the heights.

The tint is a documented substitute, not imagery: a colour ramp over true altitude in metres
(lowland green -> upland olive -> brown -> rock grey -> snow white, a conventional
hypsometric scheme), unshaded, because lighting comes later from the normals.  Where the
heights were extrapolated over nodata (``TileData.valid`` False) the tint is pulled 60 %
towards neutral grey, so filled terrain never passes for measured terrain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shaderkit.renderer.errors import UsageError

from .tiledata import TileData

# (altitude m, sRGB) stops; linear interpolation between them, clamped outside
HYPSOMETRIC_STOPS = (
    (0.0, (72, 118, 62)),
    (300.0, (112, 148, 82)),
    (800.0, (168, 172, 106)),
    (1400.0, (176, 146, 98)),
    (2000.0, (142, 112, 88)),
    (2600.0, (150, 146, 142)),
    (3200.0, (236, 236, 240)),
)
NODATA_GREY = 128
NODATA_MIX = 0.6


@dataclass(frozen=True, eq=False)
class Albedo:
    """``rgb`` uint8 (size, size, 3), row 0 = north; ``kind`` 'ortho' or 'hypsometric'."""

    rgb: np.ndarray
    kind: str


def hypsometric_tint(heights_m) -> np.ndarray:
    """Metres (any shape) -> sRGB uint8 (..., 3)."""
    h = np.asarray(heights_m, dtype=np.float64)
    alts = np.array([s[0] for s in HYPSOMETRIC_STOPS])
    cols = np.array([s[1] for s in HYPSOMETRIC_STOPS], dtype=np.float64)
    rgb = np.stack([np.interp(h, alts, cols[:, c]) for c in range(3)], axis=-1)
    return np.clip(np.rint(rgb), 0, 255).astype(np.uint8)


def _upsample(grid: np.ndarray, size: int) -> np.ndarray:
    """Bilinear from a vertex grid (edge to edge) to ``size`` pixel centres."""
    n = grid.shape[0]
    t = (np.arange(size) + 0.5) / size * (n - 1)
    i0 = np.minimum(np.floor(t).astype(np.intp), n - 2)
    f = t - i0
    rows = grid[i0] * (1.0 - f)[:, None] + grid[i0 + 1] * f[:, None]
    return rows[:, i0] * (1.0 - f)[None, :] + rows[:, i0 + 1] * f[None, :]


def tile_albedo(data: TileData, size: int = 256) -> Albedo:
    """The tile's ortho photo if it has one, else the hypsometric tint at ``size`` x ``size``."""
    if not 1 <= size <= 4096:
        raise UsageError(f"albedo size must be 1..4096, got {size}")
    if data.ortho is not None:
        return Albedo(data.ortho, "ortho")
    if data.empty:
        raise UsageError(f"tile {data.tile} is empty: it has no albedo")
    heights = data.heights_m().astype(np.float64)
    rgb = hypsometric_tint(_upsample(heights, size)).astype(np.float64)
    if data.valid is not None:
        invalid = _upsample(data.valid.astype(np.float64), size) < 0.5
        rgb[invalid] = rgb[invalid] * (1.0 - NODATA_MIX) + NODATA_GREY * NODATA_MIX
    return Albedo(np.clip(np.rint(rgb), 0, 255).astype(np.uint8), "hypsometric")
