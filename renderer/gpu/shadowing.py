"""Shadow helpers on the CPU: which cascades hold visible geometry, and the heightmap that the
compose pass ray marches (SHADOW_RAYMARCH, shaders/heightfield_shadow.glsl).

Cascade skipping ("model only what a scene needs", report section 4.3): a cascade covers the
view depths [plane_i, plane_i+1); a tile's box (its bounds, its height range, the 150 m curtain)
has its view-depth extremes at its corners, so a cascade no tile box overlaps has nothing to
receive a shadow and is not drawn.  A top-down view typically needs one or two of the four.

Heightmap: the frame's tiles resampled (bilinear on each tile's 65 x 65 grid, coarse zooms first
so the finest tile wins) into one N x N grid of camera-relative world z (alt / cos(lat) minus the
camera's z, as tile_geometry.glsl) over the tiles' union, clamped to ``max_half_extent`` around
the camera.  Grids are cached by (tiles, size, camera position).
"""

from __future__ import annotations

import math

import numpy as np

from shaderkit.renderer.terrain.geo import latitude_of_y, tile_bounds

CURTAIN_DEPTH = 150.0
MAX_HALF_EXTENT = 120_000.0


def _height_range(data, cache: dict) -> tuple[float, float]:
    key = data.tile
    hit = cache.get(key)
    if hit is None:
        h = data.heights_m()
        hit = cache[key] = (float(h.min()), float(h.max()))
        if len(cache) > 8192:
            cache.pop(next(iter(cache)))
    return hit


def tile_boxes(tiles, camera_position, cache: dict) -> np.ndarray:
    """(T, 2, 3) camera-relative min/max corners of each tile's box in world units."""
    eye = np.asarray(camera_position, dtype=np.float64)
    boxes = np.empty((len(tiles), 2, 3))
    for i, data in enumerate(tiles):
        b = tile_bounds(data.tile)
        lo, hi = _height_range(data, cache)
        scale = 1.0 / math.cos(math.radians(float(latitude_of_y(0.5 * (b.ymin + b.ymax)))))
        boxes[i, 0] = (b.xmin, b.ymin, lo * scale - CURTAIN_DEPTH)
        boxes[i, 1] = (b.xmax, b.ymax, hi * scale)
        boxes[i] -= eye
    return boxes


def cascades_needed(camera, tiles, planes, cascades: int, cache: dict) -> list[bool]:
    """Per cascade: does any tile box reach into its view-depth slice?"""
    if not tiles:
        return [False] * cascades
    boxes = tile_boxes(tiles, camera.position, cache)
    corners = np.stack([boxes[:, [i, j, k], [0, 1, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)], 1)
    depth = -(corners @ camera.view_rotation()[:3, :3].T)[..., 2]  # (T, 8) view depths
    near, far = depth.min(axis=1), depth.max(axis=1)
    return [bool(np.any((far >= planes[i]) & (near < planes[i + 1]))) for i in range(cascades)]


class HeightmapBuilder:
    """Builds (and keeps) the ray-marching heightmap and its GL texture."""

    def __init__(self, ctx, max_half_extent: float = MAX_HALF_EXTENT):
        self.ctx = ctx
        self.max_half_extent = max_half_extent
        self.texture = None
        self._key = None
        self.bounds = (0.0, 0.0, 1.0, 1.0)
        self.max_z = 0.0
        self.grid: np.ndarray | None = None

    def build_grid(self, tiles, camera_position, size: int) -> tuple[np.ndarray, tuple, float]:
        eye = np.asarray(camera_position, dtype=np.float64)
        all_b = np.array([tile_bounds(d.tile) for d in tiles], dtype=np.float64)
        r = self.max_half_extent
        xmin, ymin = max(all_b[:, 0].min(), eye[0] - r), max(all_b[:, 1].min(), eye[1] - r)
        xmax, ymax = min(all_b[:, 2].max(), eye[0] + r), min(all_b[:, 3].max(), eye[1] + r)
        side = max(xmax - xmin, ymax - ymin)  # square cells: the shader uses one cell size
        xmax, ymin = xmin + side, ymax - side
        xs = xmin + (xmax - xmin) * np.arange(size) / (size - 1)
        ys = ymax - (ymax - ymin) * np.arange(size) / (size - 1)  # row 0 = north
        grid = np.full((size, size), np.nan)
        for data in sorted(tiles, key=lambda d: d.tile.z):
            b = tile_bounds(data.tile)
            cols = np.nonzero((xs >= b.xmin) & (xs <= b.xmax))[0]
            rows = np.nonzero((ys >= b.ymin) & (ys <= b.ymax))[0]
            if not len(cols) or not len(rows):
                continue
            h = data.heights_m().astype(np.float64)
            n = h.shape[0] - 1
            gc = (xs[cols] - b.xmin) / (b.xmax - b.xmin) * n
            gr = (b.ymax - ys[rows]) / (b.ymax - b.ymin) * n
            c0 = np.clip(np.floor(gc).astype(int), 0, n - 1)
            r0 = np.clip(np.floor(gr).astype(int), 0, n - 1)
            fc, fr = (gc - c0)[None, :], (gr - r0)[:, None]
            top = h[r0][:, c0] * (1 - fc) + h[r0][:, c0 + 1] * fc
            bottom = h[r0 + 1][:, c0] * (1 - fc) + h[r0 + 1][:, c0 + 1] * fc
            grid[np.ix_(rows, cols)] = top * (1 - fr) + bottom * fr
        scale = 1.0 / np.cos(np.radians(latitude_of_y(ys)))[:, None]
        lowest = np.nanmin(grid) if np.isfinite(grid).any() else 0.0
        grid = np.where(np.isfinite(grid), grid, lowest) * scale - eye[2]
        bounds = (xmin - eye[0], ymin - eye[1], xmax - eye[0], ymax - eye[1])
        return grid.astype(np.float32), bounds, float(grid.max())

    def update(self, tiles, camera_position, size: int):
        import moderngl

        key = (tuple(d.tile for d in tiles), int(size), tuple(np.round(camera_position, 3)))
        if key == self._key and self.texture is not None:
            return self.texture
        grid, self.bounds, self.max_z = self.build_grid(tiles, camera_position, size)
        if self.texture is None or self.texture.size != (size, size):
            if self.texture is not None:
                self.texture.release()
            self.texture = self.ctx.texture((size, size), 1, dtype="f4")
            self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self.texture.repeat_x = self.texture.repeat_y = False
        self.texture.write(np.ascontiguousarray(grid).tobytes())  # row 0 north: the shader texelFetches rows as such
        self.grid, self._key = grid, key
        return self.texture

    def uniforms(self) -> dict:
        return {"heightmap_bounds": tuple(float(v) for v in self.bounds), "heightmap_max_z": self.max_z}

    def release(self) -> None:
        if self.texture is not None:
            self.texture.release()
            self.texture = None
