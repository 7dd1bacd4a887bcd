"""Height lines (HEIGHT_LINES 1 the original's, 2 true metres) on a synthetic DEM, measured.

The scene: a north-up top-down view at 47 N of a flat "lake" at exactly 500 m (a contour
height) running into a parabolic slope h = 500 + A * e^2 (e metres from the shore along a
direction THETA north of east), so contours are parallel straight lines in the image, slanted
so that rows sample them at every sub-pixel phase, and the slope at a contour grows with height.
Lines are measured as the darkening (colour without lines minus with) per pixel, and their
heights from the G-buffer positions (world z * cos(lat) = true metres).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .pipeline_support import gl_ok, shared_cache  # noqa: F401  (fixtures)

LAT0, LON0, CELL = 47.0, 11.0, 0.0001
ROWS, COLS = 240, 260
SHORE_M, A, THETA = 400.0, 0.0008, math.radians(25.0)
SIZE = (256, 256)
M_PER_DEG_LON = 6378137.0 * math.pi / 180.0 * math.cos(math.radians(LAT0))


def synthetic_dem():
    from renderer.dem import DemRaster

    east = (np.arange(COLS) + 0.5) * CELL * M_PER_DEG_LON
    north = (ROWS / 2 - 0.5 - np.arange(ROWS))[:, None] * CELL * M_PER_DEG_LON / math.cos(math.radians(LAT0))
    e = east[None, :] * math.cos(THETA) + north * math.sin(THETA)
    heights = np.where(e < SHORE_M, 500.0, 500.0 + A * (e - SHORE_M) ** 2).astype(np.float32)
    return DemRaster(heights, LON0, LAT0 + ROWS * CELL / 2, CELL, CELL, "synthetic parabola")


@pytest.fixture(scope="module")
def scene(gl_context, shared_cache):  # noqa: F811
    from renderer.camera import Camera
    from renderer.demtiles import DemTileSource
    from renderer.geo import lat_lon_alt_to_world
    from renderer.pipeline import Pipeline
    from renderer.settings import RenderSettings

    pipeline = Pipeline(gl_context, DemTileSource(synthetic_dem()), cache=shared_cache)
    lon = LON0 + (SHORE_M + 500.0) / M_PER_DEG_LON
    camera = Camera(lat_lon_alt_to_world(LAT0, lon, 3500.0), lat_lon_alt_to_world(LAT0, lon, 0.0),
                    SIZE, fov_deg=35.0)
    images = {}
    try:
        for mode in (0, 1, 2):
            images[mode] = pipeline.render(camera, RenderSettings(height_lines=mode, phong=False)).image
        wide = RenderSettings(height_lines=2, phong=False, height_lines_interval=50.0,
                              height_lines_major_every=4, height_lines_width_px=3.0)
        images["wide"] = pipeline.render(camera, wide).image
        pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    finally:
        pipeline.release()
    world = pos[..., :3] + camera.position
    lat = 2.0 * np.arctan(np.exp(world[..., 1] / 6378137.0)) - math.pi / 2.0
    return {"images": images, "world_z": world[..., 2], "true_h": world[..., 2] * np.cos(lat),
            "dist": pos[..., 3], "camera": camera}


def darkening(scene, mode) -> np.ndarray:
    """Per pixel: how much the lines darkened it, in units of the full 0.2 darkening."""
    off = scene["images"][0].astype(np.float64)
    on = scene["images"][mode].astype(np.float64)
    return (off - on).mean(axis=-1) / (0.2 * 255.0)


def line_widths(cover: np.ndarray, height: np.ndarray, spacing: float, rows, stat=np.median) -> dict:
    """Contour level -> width across the line in pixels: per row, the summed coverage of the
    pixels nearest to that level (times cos THETA: rows cross the lines slanted), then ``stat``
    over the rows; only levels well inside the rows' height range."""
    level = np.round(height / spacing).astype(int)
    lo, hi = height[rows].min() + spacing / 2, height[rows].max() - spacing / 2
    widths = {}
    for k in np.unique(level[rows]):
        if not lo <= k * spacing <= hi:
            continue
        per_row = [cover[r][level[r] == k].sum() for r in rows if (level[r] == k).any()]
        widths[int(k)] = float(stat(per_row)) * math.cos(THETA)
    return widths


def slope_at(scene, k: float) -> float:
    """|dh/de| of the parabola at the true height k (metres)."""
    return 2.0 * math.sqrt(A * max(k - 500.0, 0.0))


def middle_rows(scene):
    terrain = (scene["dist"] > 0).all(axis=1)
    rows = np.flatnonzero(terrain)
    assert len(rows) > 100, "the synthetic DEM must fill most rows"
    return rows[10:-10]


def test_true_variant_lines_sit_on_true_metre_contours(scene, gl_ok):  # noqa: F811
    cover = darkening(scene, 2)
    h = scene["true_h"]
    grad = np.hypot(*np.gradient(h))
    line = cover > 0.5
    assert line.sum() > 500
    off = np.abs(h - 100.0 * np.round(h / 100.0))
    # every covered pixel lies within its line's half width (+ the box filter) of a contour
    assert (off[line] <= grad[line] * 2.0 + 0.5).all()
    # every contour the view spans (above the shore, below the top) is drawn
    rows = middle_rows(scene)
    widths = line_widths(cover, h, 100.0, rows)
    lo, hi = h[rows].min() + 50.0, h[rows].max() - 50.0
    assert set(widths) == {k for k in range(100) if lo <= 100.0 * k <= hi} and len(widths) >= 8
    assert min(widths.values()) > 1.0, widths


def test_true_variant_width_is_constant_in_pixels(scene, gl_ok):  # noqa: F811
    cover = darkening(scene, 2)
    rows = middle_rows(scene)
    widths = line_widths(cover, scene["true_h"], 100.0, rows)
    minor = {k: w for k, w in widths.items() if k % 5 and k > 5}
    major = {k: w for k, w in widths.items() if k % 5 == 0 and k > 5}
    assert len(minor) >= 5 and major
    slopes = [slope_at(scene, 100.0 * k) for k in minor]
    assert max(slopes) / min(slopes) > 2.0  # the test spans slopes
    assert all(abs(w - 1.5) < 0.15 for w in minor.values()), minor
    assert all(abs(w - 3.0) < 0.25 for w in major.values()), major


def test_interval_major_and_width_are_configurable(scene, gl_ok):  # noqa: F811
    cover = darkening(scene, "wide")
    rows = middle_rows(scene)
    widths = line_widths(cover, scene["true_h"], 50.0, rows)
    minor = [w for k, w in widths.items() if k % 4 and k > 10]
    major = [w for k, w in widths.items() if k % 4 == 0 and k > 10]
    assert len(minor) >= 8 and major
    assert all(abs(w - 3.0) < 0.25 for w in minor), minor
    assert all(abs(w - 6.0) < 0.4 for w in major), major


def test_original_is_in_world_units_and_varies_with_slope(scene, gl_ok):  # noqa: F811
    alpha = 1.0 - np.minimum(scene["dist"] / 20000.0, 1.0)
    cover = darkening(scene, 1) / np.maximum(alpha, 1e-6)
    rows = middle_rows(scene)
    z = scene["world_z"]
    line = cover > 0.5
    # as coded: lines just above multiples of 100 world units (68.2 m apart at 47 N)
    rest = z[line] - 100.0 * np.floor(z[line] / 100.0)
    assert (rest < 10.0).all()
    # sub-pixel and aliased (dashed): the mean over rows is the width
    widths = line_widths(cover, z - 2.0, 100.0, rows, stat=np.mean)
    drawn = {k: w for k, w in widths.items() if 100.0 * k * math.cos(math.radians(LAT0)) > 520.0}
    assert len(drawn) >= 5
    assert max(drawn.values()) > 1.8 * min(drawn.values()), drawn


def test_flat_ground_at_a_contour_height_does_not_fill_in(scene, gl_ok):  # noqa: F811
    cover = darkening(scene, 2)
    h = scene["true_h"]
    rows = middle_rows(scene)
    lake = np.zeros_like(cover, dtype=bool)
    lake[rows] = np.abs(h[rows] - 500.0) < 1e-3
    # away from the shore (its own 500 m contour, legitimately drawn) nothing is darkened
    inner = lake & np.roll(lake, 4, axis=1) & np.roll(lake, -4, axis=1)
    assert inner.sum() > 2000
    assert np.abs(cover[inner]).max() < 0.02
    # the shore line is there
    shore_cols = np.flatnonzero((cover[rows] > 0.5).any(axis=0))
    assert len(shore_cols)


def test_flat_plane_on_a_contour_original_fills_a_band_true_variant_nothing(gl_context, shared_cache, gl_ok):  # noqa: F811
    """477.5 m is 700.0-700.3 world units across this view (1 / cos(lat) per vertex): the
    original fills where z - 700 < 1.5 * its width (~0.12 units on flat ground), a band of
    the plane. As a major contour of an interval of 95.5 m, the true variant draws nothing."""
    from renderer.camera import Camera
    from renderer.dem import DemRaster
    from renderer.demtiles import DemTileSource
    from renderer.geo import lat_lon_alt_to_world
    from renderer.pipeline import Pipeline
    from renderer.settings import RenderSettings

    dem = DemRaster(np.full((240, 260), 477.5, np.float32), LON0, LAT0 + 0.012, CELL, CELL, "flat")
    pipeline = Pipeline(gl_context, DemTileSource(dem), cache=shared_cache)
    lon = LON0 + 0.013
    camera = Camera(lat_lon_alt_to_world(LAT0, lon, 3000.0), lat_lon_alt_to_world(LAT0, lon, 0.0),
                    (96, 96), fov_deg=35.0)
    flat = RenderSettings(phong=False, height_lines_interval=95.5)
    try:
        off, original, true = (pipeline.render(camera, flat.replace(height_lines=m)).image.astype(float)
                               for m in (0, 1, 2))
    finally:
        pipeline.release()
    filled = (off - original).mean(axis=-1) > 20
    print(f"original: {filled.mean():.0%} of a flat plane at 477.5 m filled in")
    assert 0.05 < filled.mean() < 0.95
    assert np.abs(off - true).max() == 0
