"""A tile's raw heights with a one-texel apron from its neighbours, for seamless normals.

The per-vertex normals (NORMAL_MODE 1, tile_geometry.glsl) are central differences of the four
neighbouring height samples.  On a 65 x 65 tile the border vertices lack one of them; the
original clamps (repeats the edge sample), so the difference there spans one cell instead of
two: half the slope, the normals tilt up and a thin light line draws each tile border.  Adjacent
tiles of one zoom share their border row/column, so the missing sample is the neighbour's second
row/column: ``with_apron`` returns the (N + 2) x (N + 2) array whose inner N x N is the tile's own
raw heights (the vertex positions, unchanged) and whose one-texel ring comes from the four edge
neighbours at the same zoom (TMS: north = y + 1, the texture's row 0 is north).  Where a
neighbour is missing (outside the data, the pole rows, not at that zoom) the ring is the tile's
own edge extrapolated linearly (2 h[edge] - h[edge - 1], clamped to 0..65535): a one-sided
difference over the right distance instead of the original's half slope.  The ring's corners are
never sampled (the differences are along rows or columns only); they hold the edge's corner value.
"""

from __future__ import annotations

import numpy as np

from .geo import TileId
from .heights import TILE_SIZE, rgb_to_raw
from .tiledata import TileData

APRON = 1
APRON_SIZE = TILE_SIZE + 2 * APRON


def square_heights(raw: np.ndarray) -> np.ndarray:
    """Legacy 64 x 64 tiles lack the shared border: repeat the last row/column (an approximation)."""
    if raw.shape == (TILE_SIZE, TILE_SIZE):
        return raw
    return np.pad(raw, ((0, TILE_SIZE - raw.shape[0]), (0, TILE_SIZE - raw.shape[1])), mode="edge")


def neighbour_ids(tile: TileId) -> dict[str, TileId | None]:
    """The four edge neighbours at the same zoom (x wraps around the antimeridian, y does not)."""
    n = 1 << tile.z
    north = TileId(tile.z, tile.x, tile.y + 1) if tile.y + 1 < n else None
    south = TileId(tile.z, tile.x, tile.y - 1) if tile.y > 0 else None
    east = TileId(tile.z, (tile.x + 1) % n, tile.y) if n > 1 else None
    west = TileId(tile.z, (tile.x - 1) % n, tile.y) if n > 1 else None
    return {"north": north, "south": south, "east": east, "west": west}


def raw_heights(data: TileData | None) -> np.ndarray | None:
    """The tile's raw heights (N x N uint16, row 0 = north), None for a missing or empty tile."""
    if data is None or data.empty:
        return None
    return square_heights(rgb_to_raw(data.height_rgb))


def _extrapolate(edge: np.ndarray, inner: np.ndarray) -> np.ndarray:
    return np.clip(2 * edge.astype(np.int32) - inner.astype(np.int32), 0, 65535).astype(np.uint16)


def with_apron(raw: np.ndarray, neighbours: dict[str, np.ndarray | None]) -> np.ndarray:
    """(N + 2) x (N + 2) uint16: ``raw`` inside, the ring from ``neighbours`` (raw N x N arrays by
    "north", "south", "east", "west"; None or absent = extrapolate the tile's own edge)."""
    raw = np.asarray(raw, dtype=np.uint16)
    n = raw.shape[0]
    if raw.shape != (n, n) or n < 2:
        raise ValueError(f"square raw heights expected, got {raw.shape}")
    out = np.empty((n + 2, n + 2), dtype=np.uint16)
    out[1:-1, 1:-1] = raw
    north, south = neighbours.get("north"), neighbours.get("south")
    east, west = neighbours.get("east"), neighbours.get("west")
    # the neighbour's row/column next to the shared one (row 0 = north, col 0 = west)
    out[0, 1:-1] = north[n - 2, :] if north is not None else _extrapolate(raw[0, :], raw[1, :])
    out[-1, 1:-1] = south[1, :] if south is not None else _extrapolate(raw[-1, :], raw[-2, :])
    out[1:-1, -1] = east[:, 1] if east is not None else _extrapolate(raw[:, -1], raw[:, -2])
    out[1:-1, 0] = west[:, n - 2] if west is not None else _extrapolate(raw[:, 0], raw[:, 1])
    out[0, 0], out[0, -1], out[-1, 0], out[-1, -1] = raw[0, 0], raw[0, -1], raw[-1, 0], raw[-1, -1]
    return out


def tile_heights_with_apron(data: TileData, fetch) -> np.ndarray:
    """``with_apron`` of ``data`` with its neighbours from ``fetch(tile_id) -> TileData | None``."""
    raw = raw_heights(data)
    if raw is None:
        raise LookupError(f"tile {data.tile} is empty")
    neighbours = {side: (raw_heights(fetch(t)) if t is not None else None)
                  for side, t in neighbour_ids(TileId(*data.tile)).items()}
    return with_apron(raw, neighbours)
