"""No seams at tile borders: per-vertex normals (NORMAL_MODE 1) use the neighbouring tile's heights.

A smooth analytic DEM (a gentle sine, slopes up to ~25 deg) goes through the whole pipeline; each
terrain pixel's G-buffer normal is compared with the analytic normal at its world position.  The
per-vertex central differences plus linear interpolation leave a small error everywhere; what
matters is that pixels next to a tile border (within one cell of it) are no worse than pixels
inside the tiles.  The original (and this renderer before the height apron) clamped the samples
at the tile border: there the difference is one-sided over half the distance, i.e. half the
slope, and the normals tilt towards +z, which draws the thin light lines along tile borders.

Measured on llvmpipe (this scene, 240 x 160, tiles of zoom 11 and 12; 1700 border pixels, 15044
inside): mean normal error near borders / inside tiles = 4.88 deg / 0.65 deg (ratio 7.47) with
the clamped samples; 0.69 deg / 0.65 deg (ratio 1.05) with the apron (passes_geometry.TileTextures,
terrain/apron.py, tile_geometry.glsl).  The bound (1.5) fails the old behaviour by a factor of 5;
test_clamped_border_samples_draw_seams asserts the old ratio (> 5) as the reversed check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .pipeline_support import analytic_dem, gl_ok, shared_cache  # noqa: F401

LAT0, LON0 = 47.0, 11.0
SIZE = (240, 160)
AMPLITUDE = 300.0            # metres
KX, KY = 2 * math.pi / 2600.0, 2 * math.pi / 3400.0  # wavelengths in metres (east, north)
MAX_BORDER_RATIO = 1.5       # mean error near borders / mean error inside tiles (old: 7.47)
OLD_BORDER_RATIO_MIN = 5.0   # what the clamped (one-sided) samples give: asserted on the old shader


def _height(x, y):
    return 1500.0 + AMPLITUDE * np.sin(KX * x) * np.cos(KY * y)


def _analytic_normal(x, y):
    dx = AMPLITUDE * KX * np.cos(KX * x) * np.cos(KY * y)
    dy = -AMPLITUDE * KY * np.sin(KX * x) * np.sin(KY * y)
    n = np.stack([-dx, -dy, np.ones_like(dx)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def seam_metric(pipeline, frame) -> dict:
    """Mean angle (deg) between the G-buffer normals and the analytic ones, near tile borders
    (within one cell of a drawn tile's edge) and inside tiles (two cells or more away)."""
    from shaderkit.renderer.reference.encoding import angle_deg, octahedral_decode
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS, tile_bounds, world_to_lat_lon_alt

    g = pipeline.targets.gbuffer
    pos = g.read_all("position").astype(np.float64)
    normal = octahedral_decode(g.read_all("normal"))
    world = pos[..., :3] + np.asarray(frame.camera.position, dtype=np.float64)
    lat, lon, _ = np.moveaxis(world_to_lat_lon_alt(world), -1, 0)
    x = np.radians(lon - LON0) * EARTH_RADIUS * math.cos(math.radians(LAT0))
    y = np.radians(lat - LAT0) * EARTH_RADIUS
    # well inside the DEM, so that every neighbour exists at the drawn zoom
    terrain = (pos[..., 3] > 0) & (np.abs(lat - LAT0) < 0.035) & (np.abs(lon - LON0) < 0.035)
    cells = np.full(terrain.shape, np.inf)  # distance to the nearest border of the pixel's tile, in cells
    for tile in frame.tiles:
        b = tile_bounds(tile)
        inside = (world[..., 0] >= b.xmin) & (world[..., 0] < b.xmax) & (world[..., 1] >= b.ymin) & (world[..., 1] < b.ymax)
        cell = (b.xmax - b.xmin) / 64.0
        d = np.minimum.reduce([world[..., 0] - b.xmin, b.xmax - world[..., 0],
                               world[..., 1] - b.ymin, b.ymax - world[..., 1]]) / cell
        cells = np.where(inside, np.minimum(cells, d), cells)
    err = angle_deg(normal, _analytic_normal(x, y))
    border = terrain & (cells < 1.0)
    interior = terrain & (cells >= 2.0) & np.isfinite(cells)
    return {"border_deg": float(err[border].mean()), "interior_deg": float(err[interior].mean()),
            "border_pixels": int(border.sum()), "interior_pixels": int(interior.sum()),
            "ratio": float(err[border].mean() / err[interior].mean())}


@pytest.fixture(scope="module")
def sine_source():
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    dem = analytic_dem(_height, LAT0, LON0, 0.06, 0.06, 0.0003, "gentle sine")
    return DemTileSource(dem)


def _camera():
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    eye = lat_lon_alt_to_world(LAT0 - 0.03, LON0 - 0.01, 5500.0)
    return Camera(eye, lat_lon_alt_to_world(LAT0 + 0.005, LON0 + 0.003, 1500.0), SIZE, 60.0)


def _render(gl_context, cache, source, apron: bool):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.settings import RenderSettings

    pipeline = Pipeline(gl_context, source, cache=cache)
    pipeline.textures.apron = apron
    try:
        frame = pipeline.render(_camera(), RenderSettings(curtain_mode=0))
        metric = seam_metric(pipeline, frame)
        metric["zooms"] = sorted({t.z for t in frame.tiles})
        position = pipeline.targets.gbuffer.read_all("position")
    finally:
        pipeline.release()
    return metric, position


def test_normals_at_tile_borders_match_the_inside(gl_ok, gl_context, shared_cache, sine_source):  # noqa: F811
    metric, _ = _render(gl_context, shared_cache, sine_source, apron=True)
    print("apron:", metric)
    assert metric["border_pixels"] > 500 and metric["interior_pixels"] > 5000
    assert metric["interior_deg"] < 1.0, "the interpolated central differences follow the sine"
    assert metric["ratio"] < MAX_BORDER_RATIO, metric


def test_clamped_border_samples_draw_seams(gl_ok, gl_context, shared_cache, sine_source):  # noqa: F811
    """The reversed check: without the apron (a 65 x 65 texture, the original's one-sided clamped
    differences) the same scene's border normals are far off: the metric does see the seams."""
    metric, _ = _render(gl_context, shared_cache, sine_source, apron=False)
    print("clamped:", metric)
    assert metric["ratio"] > OLD_BORDER_RATIO_MIN, metric


def test_the_apron_moves_no_vertex(gl_ok, gl_context, shared_cache, sine_source):  # noqa: F811
    """Only the normals read the apron: the G-buffer positions are bit for bit the same."""
    _, with_apron = _render(gl_context, shared_cache, sine_source, apron=True)
    _, clamped = _render(gl_context, shared_cache, sine_source, apron=False)
    assert (with_apron[..., 3] > 0).mean() > 0.3
    assert np.array_equal(with_apron, clamped)


def test_apron_takes_the_neighbours_next_row_and_column():
    from shaderkit.renderer.terrain.apron import neighbour_ids, with_apron
    from shaderkit.renderer.terrain.geo import TileId

    n = 65
    col, row = np.meshgrid(np.arange(n + 128), np.arange(n + 128))
    plane = (1000 + 3 * col + 5 * row).astype(np.uint16)  # one plane over 3 x 3 tiles, row 0 = north

    def tile(r, c):  # tiles share their border row / column
        return plane[r * 64:r * 64 + n, c * 64:c * 64 + n]

    centre = tile(1, 1)
    out = with_apron(centre, {"north": tile(0, 1), "south": tile(2, 1), "east": tile(1, 2), "west": tile(1, 0)})
    assert out.shape == (n + 2, n + 2)
    assert np.array_equal(out[1:-1, 1:-1], centre)
    assert np.array_equal(out[0, 1:-1], plane[63, 64:64 + n]) and np.array_equal(out[-1, 1:-1], plane[129, 64:64 + n])
    assert np.array_equal(out[1:-1, 0], plane[64:64 + n, 63]) and np.array_equal(out[1:-1, -1], plane[64:64 + n, 129])
    # no neighbours: the edge extrapolated, the same plane (not the clamp's repeated edge)
    alone = with_apron(centre, {})
    assert np.array_equal(alone[1:-1, :], out[1:-1, :]) and np.array_equal(alone[:, 1:-1], out[:, 1:-1])
    flat = with_apron(np.zeros((n, n), np.uint16) + np.arange(n, dtype=np.uint16)[None, ::-1], {})
    assert flat[1, -1] == 0, "clamped to 0 below"
    ids = neighbour_ids(TileId(3, 0, 7))
    assert ids == {"north": None, "south": TileId(3, 0, 6), "east": TileId(3, 1, 7), "west": TileId(3, 7, 7)}
