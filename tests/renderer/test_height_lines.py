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
# columns added west / east of the 260 (the same formula): the view spans -203 .. 2003 m east of
# LON0, the 260 columns 0 .. 1983 m; beyond a DEM's edge nothing is drawn (issue 15, item 3b)
# where the clamped heights used to fill the frame's sides
PAD_W, PAD_E = 30, 10
SHORE_M, A, THETA = 400.0, 0.0008, math.radians(25.0)
SIZE = (256, 256)
M_PER_DEG_LON = 6378137.0 * math.pi / 180.0 * math.cos(math.radians(LAT0))


def synthetic_dem():
    from shaderkit.renderer.terrain.dem import DemRaster

    east = (np.arange(-PAD_W, COLS + PAD_E) + 0.5) * CELL * M_PER_DEG_LON
    north = (ROWS / 2 - 0.5 - np.arange(ROWS))[:, None] * CELL * M_PER_DEG_LON / math.cos(math.radians(LAT0))
    e = east[None, :] * math.cos(THETA) + north * math.sin(THETA)
    heights = np.where(e < SHORE_M, 500.0, 500.0 + A * (e - SHORE_M) ** 2).astype(np.float32)
    return DemRaster(heights, LON0 - PAD_W * CELL, LAT0 + ROWS * CELL / 2, CELL, CELL, "synthetic parabola")


@pytest.fixture(scope="module")
def scene(gl_context, shared_cache):  # noqa: F811
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.demtiles import DemTileSource
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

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
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.dem import DemRaster
    from shaderkit.renderer.terrain.demtiles import DemTileSource
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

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


# --- analytic tilted planes: width in pixels and spacing in true metres ------------------------
# A plane h = PLANE_H0 + tan(slope) * (metres along an azimuth 25 deg north of east), as a DEM
# linear in lon/lat (bilinear sampling and the pyramid reproduce it exactly, up to the 1/8 m
# height step), seen along its normal from ``dist`` true metres, 64 x 64 px.  Width of a line in
# the image: its summed darkening inside a strip of +-4 px around the contour, over the strip's
# length (strip pixels / 8); pixel offsets come from the G-buffer heights (true metres).

PLANE_H0, PLANE_PX, PLANE_ASPECT = 4000.0, 64, math.radians(25.0)
PLANE_INTERVALS = (100.0, 200.0, 400.0, 500.0, 1000.0, 2000.0, 4000.0)  # each divides PLANE_H0
LATITUDES, SLOPES, DISTANCES = (0.0, 47.0, 70.0), (1, 5, 30, 60, 80), (100, 1000, 5000, 20000)


def plane_view(lat, slope_deg, dist, h0=PLANE_H0):
    """(DemRaster, Camera, metres per pixel) for the plane at (lat, 11 E) seen from ``dist``."""
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.terrain.dem import DemRaster
    from shaderkit.renderer.terrain.geo import height_scale, lat_lon_alt_to_world

    fov = min(30.0, 2.0 * math.degrees(math.atan(2500.0 / dist)))  # heights stay in 0..8191 m
    half = dist * math.tan(math.radians(fov) / 2.0)
    m_lat = 6378137.0 * math.pi / 180.0
    m_lon = m_lat * math.cos(math.radians(lat))
    cells, extent = 96, max(2.5 * half, 200.0)
    cl, cp = 2.0 * extent / cells / m_lon, 2.0 * extent / cells / m_lat
    west, north = LON0 - cells / 2 * cl, lat + cells / 2 * cp
    east_m = (west + (np.arange(cells) + 0.5) * cl - LON0) * m_lon
    north_m = (north - (np.arange(cells) + 0.5) * cp - lat) * m_lat
    g = math.tan(math.radians(slope_deg))
    h = h0 + g * (east_m[None, :] * math.cos(PLANE_ASPECT) + north_m[:, None] * math.sin(PLANE_ASPECT))
    dem = DemRaster(h.astype(np.float32), west, north, cl, cp, f"plane {slope_deg} deg")
    s, c = math.sin(math.radians(slope_deg)), math.cos(math.radians(slope_deg))
    normal = np.array([-s * math.cos(PLANE_ASPECT), -s * math.sin(PLANE_ASPECT), c])
    target = lat_lon_alt_to_world(lat, LON0, h0)
    scale = float(height_scale(lat))  # world units per metre, the same along every axis here
    camera = Camera(target + normal * dist * scale, target, (PLANE_PX, PLANE_PX), fov_deg=fov,
                    near=max(1.0, 0.05 * dist * scale), far=20.0 * dist * scale)
    return dem, camera, 2.0 * half / PLANE_PX


def render_plane(gl_context, cache, lat, slope_deg, dist, settings_list, h0=PLANE_H0):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    dem, camera, metres_px = plane_view(lat, slope_deg, dist, h0)
    pipeline = Pipeline(gl_context, DemTileSource(dem), cache=cache)
    try:
        images = [pipeline.render(camera, s).image.astype(np.float64) for s in settings_list]
        pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    finally:
        pipeline.release()
    world = pos[..., :3] + camera.position
    lat_px = 2.0 * np.arctan(np.exp(world[..., 1] / 6378137.0)) - math.pi / 2.0
    assert (pos[..., 3] > 0).all(), "the plane must fill the view"
    return images, world[..., 2] * np.cos(lat_px), world[..., 2], pos[..., 3], metres_px


def strip_widths(cover, height, spacing, offset=0.0, half=4.0, margin=3) -> dict:
    """Contour level -> line width in px (see above); levels whose strip the image cuts off
    on one side are left out."""
    inner = (slice(margin, -margin),) * 2
    gy, gx = np.gradient(height)
    grad, c, h = np.hypot(gx, gy)[inner], cover[inner], height[inner] - offset
    level = np.round(h / spacing)
    px = (h - level * spacing) / grad
    widths = {}
    for k in np.unique(level):
        strip = (level == k) & (np.abs(px) < half)
        length = strip.sum() / (2.0 * half)
        if length >= 10 and px[strip].min() < 1.0 - half and px[strip].max() > half - 1.0:
            widths[int(k)] = float(c[strip].sum() / length)
    return widths


@pytest.mark.slow
def test_true_variant_width_on_planes_slopes_1_to_80_deg_100m_to_20km(gl_context, shared_cache, gl_ok):  # noqa: F811
    """HEIGHT_LINES 2: +-0.25 px of 1.5 px (minor) and 3 px (major) on every (latitude, slope,
    distance) of the grid (3 x 5 x 4, each with the 4000 m line major and minor) except 1 deg at
    100 m.  Measured: worst error 0.084 px over the rest (2 deg at 100 m: 1.58-1.70 px); at
    1 deg and 100 m the lines are 1.97-2.11 px (minor) and 3.61-3.87 px (major) wide.  Not the
    shader: the tile format stores heights in 1/8 m steps, one step is 7.2 m of run at 1 deg, and
    the close view's fine mesh (metre-scale vertex spacing) is faceted, each facet's gradient off
    by its vertices' rounding, so the contour breaks into offset pieces at facet edges (the same
    1 deg plane at 100 m through a 10 deg fov, a few facets across the view, measures 1.52 px).
    The interval grows with distance and slope (100 m .. 4 km) so lines stay >= 12 px apart:
    closer than 6 px they fade out by design (100 m lines at 20 km on 80 deg would be 1.3 px apart)."""
    from shaderkit.renderer.scene.settings import RenderSettings

    worst = 0.0
    for lat in LATITUDES:
        for slope in SLOPES:
            for dist in DISTANCES:
                metres_px = 2.0 * dist * math.tan(math.radians(min(30.0, 2.0 * math.degrees(
                    math.atan(2500.0 / dist)))) / 2.0) / PLANE_PX
                need = 12.0 * metres_px * math.sin(math.radians(slope))
                interval = next(v for v in PLANE_INTERVALS if v >= need)
                base = RenderSettings(phong=False, height_lines_interval=interval)
                (off, *ons), true_h, *_ = render_plane(
                    gl_context, shared_cache, lat, slope, dist,
                    [base] + [base.replace(height_lines=2, height_lines_major_every=m) for m in (5, 3)])
                for every, on in zip((5, 3), ons):  # the 4000 m line is major, then minor
                    widths = strip_widths((off - on).mean(axis=-1) / (0.2 * 255.0), true_h, interval)
                    assert widths, (lat, slope, dist)
                    error = max(abs(w - (3.0 if k % every == 0 else 1.5)) for k, w in widths.items())
                    if slope == 1 and dist == 100:
                        print(f"excluded: lat {lat} slope {slope} dist {dist}: {widths}")
                        continue
                    assert error <= 0.25, (lat, slope, dist, interval, every, widths)
                    worst = max(worst, error)
    print(f"true variant: worst width error {worst:.3f} px over the tested grid")


def test_original_width_varies_and_true_spacing_holds_at_0_47_70_deg(gl_context, shared_cache, gl_ok):  # noqa: F811
    """HEIGHT_LINES 1 (the original) on the same planes: its width is set in world-z units, so
    in pixels it is no target at all (measured 0 px, sub-pixel dashes missing every pixel
    centre, .. 7.6 px); beyond 19 km it draws
    nothing.  Spacing: the true variant's lines sit on multiples of 100 true metres (to 0.1 px)
    at 0, 47 and 70 deg, the original's on multiples of 100 world units = 100 cos(lat) m."""
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.geo import height_scale

    base = RenderSettings(phong=False)
    widths_px, checked = [], 0
    for lat in LATITUDES:
        scale = float(height_scale(lat))
        for slope, dist in ((5, 1000), (30, 1000), (60, 5000), (80, 100), (30, 20000)):
            line_w = (2.0 + dist / 5000.0) * 5.0 * max(0.01, (1.0 - math.cos(math.radians(slope))) / 2.0)
            h0 = (100.0 * round(PLANE_H0 * scale / 100.0) + 0.75 * line_w) / scale  # a line mid-view
            (off, orig, true), true_h, world_z, dist_px, _ = render_plane(
                gl_context, shared_cache, lat, slope, dist,
                [base, base.replace(height_lines=1), base.replace(height_lines=2)], h0)
            alpha = 1.0 - np.minimum(dist_px / 20000.0, 1.0)
            cover = (off - orig).mean(axis=-1) / (0.2 * 255.0)
            if dist >= 19000:
                assert np.abs(cover).max() < 0.01
                continue
            cover /= np.maximum(alpha, 1e-6)
            lw_px = line_w * (2.0 + dist_px / 5000.0) / (2.0 + dist / 5000.0)  # per pixel distance
            line = cover > 0.5  # sub-pixel lines are dashes: some have no such pixel
            rest = world_z[line] - 100.0 * np.floor(world_z[line] / 100.0)
            assert (rest < 1.5 * lw_px[line] + 0.05).all(), (lat, slope, dist)
            half = 4.0 + 1.5 * line_w / np.hypot(*np.gradient(world_z)).mean()
            w = strip_widths(cover, world_z, 100.0, offset=0.75 * line_w, half=half)
            widths_px += list(w.values())
            # the true variant: coverage centred on multiples of 100 true metres
            t_cover = (off - true).mean(axis=-1) / (0.2 * 255.0)
            gy, gx = np.gradient(true_h)
            px = (true_h - 100.0 * np.round(true_h / 100.0)) / np.hypot(gx, gy)
            near = (np.abs(px) < 4.0) & (t_cover > 0.05)
            near[:3], near[-3:], near[:, :3], near[:, -3:] = False, False, False, False
            if near.sum() > 20 and px[near].min() < -0.5 and px[near].max() > 0.5:  # both sides in view
                checked += 1
                assert abs(np.average(px[near], weights=t_cover[near])) < 0.1, (lat, slope, dist)
    print(f"original: line widths {min(widths_px):.2f} .. {max(widths_px):.2f} px")
    assert len(widths_px) >= 6 and max(widths_px) > 5 * min(widths_px) and checked >= 6
    assert max(abs(w - 1.5) for w in widths_px) > 1.0
