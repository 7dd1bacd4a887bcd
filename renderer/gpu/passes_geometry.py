"""Tile drawing: the shared index strip, per-tile GPU textures, the geometry and shadow passes.

The tile mesh has no vertex buffer: ``tile_geometry.glsl`` builds every vertex from
gl_VertexID, so a tile is one draw of one index strip with its own uniforms and textures.
The strip is the original's ``surface_quads_with_curtains``: the 65 x 65 grid row by row with
degenerate joins (8446 indices), then the curtain ring pairing each border vertex with its
curtain vertex, closed on the first pair (514), 8960 in all.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

from shaderkit.renderer.errors import SourceReadError, TileServerError
from shaderkit.renderer.terrain.albedo import tile_albedo
from shaderkit.renderer.terrain.apron import neighbour_ids, square_heights, tile_heights_with_apron
from shaderkit.renderer.terrain.geo import TileId, height_scale, latitude_of_y, tile_bounds, tile_vertex_grid
from shaderkit.renderer.terrain.heights import TILE_SIZE, rgb_to_raw
from shaderkit.renderer.terrain.tiledata import TileData
from shaderkit.renderer.terrain.tilesource import fetch_all

TEXTURE_UNIT_HEIGHT = 0
TEXTURE_UNIT_ORTHO = 1
GL_CLIP_DISTANCE0 = 0x3000  # tile_geometry.glsl's no-data cut (gl_ClipDistance[0])


def surface_quads(n: int) -> list[int]:
    indices = []
    for row in range(n - 1):
        for col in range(n):
            indices += (col + row * n, col + (row + 1) * n)
        indices += ((row + 1) * n + n - 1, (row + 1) * n)
    return indices[:-2]


def surface_quads_with_curtains(n: int = TILE_SIZE) -> np.ndarray:
    """The original's strip (checked against its unit test vectors for n = 2, 3)."""
    indices = surface_quads(n)
    curtain = first = n * n
    border = ([(row, n - 1) for row in range(n - 1, 0, -1)] + [(0, col) for col in range(n - 1, 0, -1)]
              + [(row, 0) for row in range(n - 1)] + [(n - 1, col) for col in range(n - 1)])
    for row, col in border:
        indices += (col + row * n, curtain)
        curtain += 1
    indices += ((n - 1) * n + n - 1, first)
    return np.asarray(indices, dtype=np.uint16 if n * n + 4 * n < 65536 else np.uint32)


class TileTextures:
    """GPU textures per tile (R16UI heights, RGB8 albedo with mipmaps), least recently used out.

    With a ``source`` (and ``apron`` True, the default) the height texture is 67 x 67: the tile's
    65 x 65 raw heights inside a one-texel ring from its four neighbours at the same zoom, fetched
    through ``source`` (terrain/apron.py; a missing neighbour: the edge extrapolated), so that
    tile_geometry.glsl's border normals see both sides of the border.  Without a source, or with
    ``apron`` False, 65 x 65 as the original (clamped, one-sided differences at the borders); the
    shader tells the two apart by the texture's size.  ``neighbour_fetches``: neighbour tiles
    asked of the source for the uploads so far (the sources cache them).

    No data: a tile with a ``valid`` mask (heights extrapolated over nodata or beyond the DEM's
    edge) gets an RG16UI texture whose G channel is 1 where its own sample is not valid (the
    apron ring copies the tile's edge); tile_geometry.glsl reads G and clips the surface over no
    data (gl_ClipDistance[0]: TileDrawer enables GL_CLIP_DISTANCE0).  Every other tile stays
    R16UI, whose G reads 0 (the GL and ES rule for missing components): all valid, as in the
    browser viewer's R16UI tiles.
    """

    def __init__(self, ctx, capacity: int = 512, source=None, *, apron: bool = True):
        self.ctx = ctx
        self.capacity = capacity
        self.source = source
        self.apron = apron
        self._items: OrderedDict[TileId, tuple] = OrderedDict()
        self.uploads = 0
        self.neighbour_fetches = 0
        self.albedo_kinds: set[str] = set()

    def _fetch_neighbour(self, known: dict | None):
        def fetch(tile: TileId) -> TileData | None:
            if known is not None and tile in known:
                return known[tile]
            self.neighbour_fetches += 1
            try:
                return self.source.fetch(tile)
            except (TileServerError, SourceReadError):  # a neighbour that fails: extrapolate
                return None
        return fetch

    def heights(self, data: TileData, known: dict | None = None) -> np.ndarray:
        """The height texture's texels: (65, 65) or, with the apron, (67, 67) uint16, row 0 = north."""
        if self.source is None or not self.apron:
            return np.ascontiguousarray(square_heights(rgb_to_raw(data.height_rgb)))
        return np.ascontiguousarray(tile_heights_with_apron(data, self._fetch_neighbour(known)))

    def prefetch_neighbours(self, tiles: list[TileData], workers: int = 4) -> dict:
        """The neighbours that uploading ``tiles`` will need, fetched in parallel threads (HTTP
        latency overlaps), with ``tiles`` themselves: pass the result to ``get`` as ``known``."""
        known = {d.tile: d for d in tiles}
        if self.source is None or not self.apron:
            return known
        need = [n for d in tiles if d.tile not in self._items
                for n in neighbour_ids(TileId(*d.tile)).values() if n is not None and n not in known]
        if need:
            need = list(dict.fromkeys(need))
            self.neighbour_fetches += len(need)
            try:
                known.update(fetch_all(self.source, need, workers=workers))
            except (TileServerError, SourceReadError):
                pass  # get() retries them one by one and extrapolates the ones that fail
        return known

    def get(self, data: TileData, known: dict | None = None) -> tuple:
        import moderngl

        item = self._items.get(data.tile)
        if item is not None:
            self._items.move_to_end(data.tile)
            return item
        raw = self.heights(data, known)
        texels = with_nodata_channel(raw, data.valid)
        heights = self.ctx.texture((raw.shape[1], raw.shape[0]), texels.shape[2] if texels.ndim == 3 else 1,
                                   texels.tobytes(), dtype="u2")
        heights.filter = (moderngl.NEAREST, moderngl.NEAREST)
        heights.repeat_x = heights.repeat_y = False
        albedo = tile_albedo(data)
        rgb = np.ascontiguousarray(albedo.rgb, dtype=np.uint8)
        ortho = self.ctx.texture((rgb.shape[1], rgb.shape[0]), 3, rgb.tobytes())
        ortho.repeat_x = ortho.repeat_y = False
        ortho.build_mipmaps()
        ortho.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        item = (heights, ortho, albedo.kind)
        self.albedo_kinds.add(albedo.kind)
        self._items[data.tile] = item
        self.uploads += 1
        while len(self._items) > self.capacity:
            _, (h, o, _) = self._items.popitem(last=False)
            h.release()
            o.release()
        return item

    def drop(self, tile: TileId) -> None:
        """Forget one tile's textures (a stand-in uploaded without its apron), if cached."""
        item = self._items.pop(TileId(*tile), None)
        if item is not None:
            item[0].release()
            item[1].release()

    def release(self) -> None:
        for h, o, _ in self._items.values():
            h.release()
            o.release()
        self._items.clear()


def with_nodata_channel(raw: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """The height texture's texels: ``raw`` (R16UI) when every sample is valid, else (H, W, 2)
    uint16 (RG16UI): R the heights, G 1 where the tile's own sample rests on no data, 0 where it
    is valid.  ``valid``: the tile's N x N mask (row 0 = north); a texture with the apron is
    (N + 2) x (N + 2) and its ring takes the nearest edge sample's flag."""
    if valid is None:
        return raw
    nodata = (~np.asarray(valid, dtype=bool)).astype(np.uint16)
    nodata = square_heights(nodata)
    pad = (raw.shape[0] - nodata.shape[0]) // 2
    if pad < 0 or raw.shape[0] - nodata.shape[0] != 2 * pad or raw.shape[0] != raw.shape[1]:
        raise ValueError(f"valid mask {np.shape(valid)} does not fit height texels {raw.shape}")
    if pad:
        nodata = np.pad(nodata, pad, mode="edge")
    return np.ascontiguousarray(np.stack([raw, nodata], axis=-1))


def cut_heights(data: TileData) -> np.ndarray:
    """World z of the tile's valid samples beside a no-data one (4-neighbours): the last vertices
    before tile_geometry.glsl's cut.  Empty for a tile without a mask (or an empty tile)."""
    if data.valid is None or data.height_rgb is None:
        return np.empty(0)
    nodata = ~np.asarray(data.valid, dtype=bool)
    beside = np.zeros_like(nodata)
    beside[1:] |= nodata[:-1]
    beside[:-1] |= nodata[1:]
    beside[:, 1:] |= nodata[:, :-1]
    beside[:, :-1] |= nodata[:, 1:]
    rows, cols = np.nonzero(beside & ~nodata)
    _, ys = tile_vertex_grid(data.tile, nodata.shape[0])
    return data.heights_m()[rows, cols] * height_scale(latitude_of_y(ys[rows, cols]))


def _centre_y(tile: TileId) -> float:
    b = tile_bounds(tile)
    return 0.5 * (b.ymin + b.ymax)


def ground_samples(data: TileData) -> tuple[np.ndarray, float | None]:
    """A tile's part in ``ground_height``: its ``cut_heights`` and its median world z (None
    for an empty tile)."""
    median = (None if data.height_rgb is None else
              float(np.median(data.heights_m()) * height_scale(latitude_of_y(_centre_y(data.tile)))))
    return cut_heights(data), median


def ground_height(tiles: list[TileData], camera_z: float, samples=ground_samples) -> float:
    """World z of the plane atmosphere_bg.frag shows beyond the data (its ``ground_height``).

    The median height of the cut (``cut_heights`` of the drawn tiles) below the camera, so that
    the ground meets the terrain's last pixels at the distance they are seen at and the haze on
    both sides matches (ground shows just past a cut point only when the ray passes over it,
    downwards: cut points above the camera never border it); where no drawn tile reaches no
    data (a tile tree that simply ends) the median of the drawn tiles' heights; 0 (sea level,
    as the original) without tiles.  At most 1 m below the camera: a plane above it would face
    away from every downward ray.  ``samples``: ``ground_samples`` or a cache of it (GroundSamples).
    """
    per_tile = [samples(d) for d in tiles]
    cut = [c for c, _ in per_tile if c.size]
    if cut:
        cut = np.concatenate(cut)
        below = cut[cut < camera_z]
        height = float(np.median(below if below.size else cut))
    else:
        medians = [m for _, m in per_tile if m is not None]
        height = float(np.median(medians)) if medians else 0.0
    return min(height, float(camera_z) - 1.0)


class GroundSamples:
    """``ground_samples`` of each tile, computed once (a tile's cut never changes), so a frame's
    ``ground_height`` only takes medians; the last ``capacity`` tiles are kept."""

    def __init__(self, capacity: int = 2048):
        self.capacity = capacity
        self._items: OrderedDict[TileId, tuple] = OrderedDict()

    def __call__(self, data: TileData) -> tuple:
        item = self._items.get(data.tile)
        if item is None:
            item = self._items[data.tile] = ground_samples(data)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)
        else:
            self._items.move_to_end(data.tile)
        return item


def relative_bounds(tile: TileId, camera_position) -> tuple[float, float, float, float]:
    """Tile bounds minus the camera, in float64 before the GPU's float32."""
    b = tile_bounds(tile)
    cx, cy = float(camera_position[0]), float(camera_position[1])
    return (b.xmin - cx, b.ymin - cy, b.xmax - cx, b.ymax - cy)


class TileDrawer:
    """Draws a list of tiles with one program handle (geometry or shadow pass).

    GL_CLIP_DISTANCE0 is on while the tiles draw (and off after, as the screen passes write no
    clip distance): tile_geometry.glsl's gl_ClipDistance[0] cuts the surface over no data.
    ``clip_nodata`` False leaves it off, for programs that write no clip distance (the GLSL ES
    texts, which discard instead, drawn on desktop GL by a test).
    """

    def __init__(self, ctx, textures: TileTextures):
        self.ctx = ctx
        self.textures = textures
        self.indices = surface_quads_with_curtains()
        self.index_buffer = ctx.buffer(self.indices.tobytes())
        self.index_size = self.indices.dtype.itemsize
        self.draws = 0
        self.clip_nodata = True

    def draw(self, handle, tiles: list[TileData], camera_position, limit: int | None = None) -> int:
        import moderngl

        vao = handle.vertex_array(self.index_buffer, self.index_size)
        handle.set(height_texture=TEXTURE_UNIT_HEIGHT, ortho_texture=TEXTURE_UNIT_ORTHO)
        program = handle.program
        bounds = program.get("tile_bounds", None)
        tile_id = program.get("tile_id", None)
        count = 0
        if self.clip_nodata:
            self.ctx.enable_direct(GL_CLIP_DISTANCE0)
        try:
            for data in tiles[:limit]:
                heights, ortho, _ = self.textures.get(data)
                heights.use(TEXTURE_UNIT_HEIGHT)
                ortho.use(TEXTURE_UNIT_ORTHO)
                if bounds is not None:
                    bounds.value = relative_bounds(data.tile, camera_position)
                if tile_id is not None:
                    tile_id.value = (data.tile.x, data.tile.y, data.tile.z)
                vao.render(moderngl.TRIANGLE_STRIP)
                count += 1
        finally:
            self.ctx.disable_direct(GL_CLIP_DISTANCE0)
        self.draws += count
        return count

    def release(self) -> None:
        self.index_buffer.release()
