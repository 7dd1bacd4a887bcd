"""Which tiles to draw: quadtree refinement by screen-space error, frustum culling, front-to-back order.

As the original (REFERENCE.md section 1): from the root, a tile is refined while its zoom is
below the cap, its bounding box meets the view frustum, and its projected size
``viewport_h * 0.5 * s / tan(fov/2) / d`` (``s = sqrt(2) * tile_width / 256``, ``d`` = camera to
the nearest point of the box) is at least the permissible error ``1 / quality`` pixels.  The
leaves inside the frustum are drawn, sorted front to back by the 2D distance from the camera
to their south-west corner (the original's key; ``sort="nearest"`` uses the 3D box distance).

Not in the original: a tile budget (``max_tiles``).  Refinement runs largest screen error first,
so when the budget ends refinement, what is left coarse is what matters least; without hitting
the budget the result equals plain recursive refinement.  Tiles outside the source's coverage
are neither refined nor drawn.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.terrain.geo import (
    MAX_ZOOM,
    ORIGIN_SHIFT,
    Bounds,
    TileId,
    mercator_to_lonlat,
    tile_bounds,
    tile_width,
)
from shaderkit.renderer.terrain.heights import MAX_HEIGHT

from .camera import Camera

SURFACE_TRIANGLES_PER_TILE = 2 * 64 * 64  # 65 x 65 vertices
CURTAIN_TRIANGLES_PER_TILE = 2 * 256  # one quad per border vertex
TRIANGLES_PER_TILE = SURFACE_TRIANGLES_PER_TILE + CURTAIN_TRIANGLES_PER_TILE  # 8704 (strip: 8960 indices)
ORTHO_TILE_SIZE = 256
DEFAULT_HEIGHT_RANGE = (0.0, MAX_HEIGHT)  # all the encoding can hold: never culls a visible tile
SORT_KEYS = ("sw_corner", "nearest")

HeightRange = Callable[[TileId], "tuple[float, float] | None"]


@dataclass(frozen=True)
class SelectionStats:
    visited: int
    refined: int
    culled: int  # leaves outside the frustum
    outside_coverage: int
    drawn: int
    triangles: int
    deepest_zoom: int
    budget_exhausted: bool
    per_zoom: dict[int, int] = field(default_factory=dict)

    def summary(self) -> str:
        zooms = " ".join(f"z{z}:{n}" for z, n in sorted(self.per_zoom.items()))
        return (f"{self.drawn} tiles, {self.triangles} triangles ({zooms}); visited {self.visited}, "
                f"culled {self.culled}" + ("; tile budget exhausted" if self.budget_exhausted else ""))


@dataclass(frozen=True)
class Selection:
    tiles: tuple[TileId, ...]  # front to back
    sort_keys: tuple[float, ...]
    stats: SelectionStats


def _lat_rad(y: float) -> float:
    return 2.0 * math.atan(math.exp(y * math.pi / ORIGIN_SHIFT)) - math.pi / 2.0


def tile_aabb(tile: TileId, height_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """World-space box of the tile: heights (m) scaled by 1/cos(lat) at the worst latitudes."""
    b = tile_bounds(tile)
    _, lats = mercator_to_lonlat(0.0, np.array([b.ymin, b.ymax]))
    abs_lats = np.abs(lats)
    crosses_equator = b.ymin < 0.0 < b.ymax
    scale_low = 1.0 if crosses_equator else 1.0 / math.cos(math.radians(abs_lats.min()))
    scale_high = 1.0 / math.cos(math.radians(abs_lats.max()))
    lo_h, hi_h = height_range
    z_lo = lo_h * (scale_low if lo_h >= 0.0 else scale_high)
    z_hi = hi_h * (scale_high if hi_h >= 0.0 else scale_low)
    return np.array([b.xmin, b.ymin, z_lo]), np.array([b.xmax, b.ymax, z_hi])


def box_distance(point: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Distance from ``point`` to the nearest point of the box (0 inside)."""
    return float(np.linalg.norm(np.maximum(np.maximum(lo - point, 0.0), point - hi)))


def box_in_frustum(planes: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Conservative: False only when the box lies wholly outside one plane."""
    corner = np.where(planes[:, :3] >= 0.0, hi, lo)  # the corner furthest along each normal
    return bool(np.all(np.einsum("ij,ij->i", planes[:, :3], corner) + planes[:, 3] >= 0.0))


def select_tiles(camera: Camera, *, quality: float = 0.5, max_zoom: int = 18, source=None,
                 height_range: HeightRange | None = None, coverage: Bounds | None = None,
                 sort: str = "sw_corner", max_tiles: int = 4096) -> Selection:
    """Tiles to draw for ``camera``; ``source`` (a tile source) supplies height ranges, coverage and
    its own zoom cap unless given explicitly."""
    if not (isinstance(quality, (int, float)) and math.isfinite(quality) and quality > 0.0):
        raise UsageError(f"quality must be a positive number, got {quality!r}")
    if not 0 <= int(max_zoom) <= MAX_ZOOM:
        raise UsageError(f"max_zoom must be 0..{MAX_ZOOM}, got {max_zoom}")
    if sort not in SORT_KEYS:
        raise UsageError(f"unknown sort {sort!r}; valid: {', '.join(SORT_KEYS)}")
    if max_tiles < 1:
        raise UsageError(f"max_tiles must be >= 1, got {max_tiles}")
    if source is not None:
        max_zoom = min(int(max_zoom), int(source.max_zoom))
        height_range = height_range or source.height_range
        coverage = coverage if coverage is not None else source.coverage

    threshold_px = 1.0 / quality
    planes = [tuple(float(v) for v in plane) for plane in camera.frustum_planes()]
    ex, ey, ez = (float(v) for v in camera.position)
    px_scale = float(camera.to_screen_space(math.sqrt(2.0) / ORTHO_TILE_SIZE, 1.0))

    def examine(tile: TileId):
        # per tile and per frame: plain floats, several times faster than small numpy arrays
        lo_h, hi_h = (height_range(tile) if height_range else None) or DEFAULT_HEIGHT_RANGE
        w = tile_width(tile.z)
        x0 = -ORIGIN_SHIFT + tile.x * w
        y0 = -ORIGIN_SHIFT + tile.y * w
        x1, y1 = x0 + w, y0 + w
        cos_a = math.cos(_lat_rad(y0))
        cos_b = math.cos(_lat_rad(y1))
        cos_eq = 1.0 if y0 < 0.0 < y1 else max(cos_a, cos_b)
        cos_pole = min(cos_a, cos_b)
        z0 = lo_h / (cos_eq if lo_h >= 0.0 else cos_pole)
        z1 = hi_h / (cos_pole if hi_h >= 0.0 else cos_eq)
        rx0, ry0, rz0, rx1, ry1, rz1 = x0 - ex, y0 - ey, z0 - ez, x1 - ex, y1 - ey, z1 - ez
        visible = True
        for a, b, c, d in planes:
            if (a * (rx1 if a >= 0.0 else rx0) + b * (ry1 if b >= 0.0 else ry0)
                    + c * (rz1 if c >= 0.0 else rz0) + d) < 0.0:
                visible = False
                break
        dx = max(rx0, 0.0, -rx1)
        dy = max(ry0, 0.0, -ry1)
        dz = max(rz0, 0.0, -rz1)
        distance = math.sqrt(dx * dx + dy * dy + dz * dz)
        error_px = math.inf if distance == 0.0 else px_scale * w / distance
        return visible, error_px, distance, (x0, y0)

    visited = refined = culled = outside = 0
    budget_exhausted = False
    drawn: list[tuple[TileId, float, tuple[float, float]]] = []
    heap: list = []
    counter = 0  # tie-breaker: the heap never compares TileIds of equal error

    def push(tile: TileId):
        nonlocal visited, outside, counter
        visited += 1
        if coverage is not None and not tile_bounds(tile).intersects(coverage):
            outside += 1
            return
        visible, error_px, distance, lo = examine(tile)
        heapq.heappush(heap, (-error_px, counter, tile, visible, distance, lo))
        counter += 1

    push(TileId(0, 0, 0))
    while heap:
        neg_error, _, tile, visible, distance, lo = heapq.heappop(heap)
        wants_refine = tile.z < max_zoom and visible and -neg_error >= threshold_px
        if wants_refine and len(drawn) + culled + len(heap) + 4 <= max_tiles:
            refined += 1
            for child in tile.children():
                push(child)
            continue
        budget_exhausted |= wants_refine
        if visible:
            drawn.append((tile, distance, lo))
        else:
            culled += 1

    def key(item) -> float:
        tile, distance, lo = item
        if sort == "nearest":
            return distance
        return math.hypot(lo[0] - ex, lo[1] - ey)

    ordered = sorted(drawn, key=key)
    per_zoom: dict[int, int] = {}
    for tile, *_ in ordered:
        per_zoom[tile.z] = per_zoom.get(tile.z, 0) + 1
    stats = SelectionStats(visited=visited, refined=refined, culled=culled, outside_coverage=outside,
                           drawn=len(ordered), triangles=len(ordered) * TRIANGLES_PER_TILE,
                           deepest_zoom=max(per_zoom, default=0), budget_exhausted=budget_exhausted,
                           per_zoom=per_zoom)
    return Selection(tuple(t for t, *_ in ordered), tuple(key(i) for i in ordered), stats)
