"""Ground truth for cast shadows and ambient occlusion (renderer/groundtruth.py).

Analytic checks, each with its tolerance and why:
- flat plane: AO exactly 1 (the slice sums are normalised by their own open-sky sum), never shadowed;
- canyon floor (infinite in y by edge clamping, walls of slope H / c whose top edges are exactly at
  x = +-W/2): V = 1 / sqrt(1 + (2H/W)^2).  That closed form is the cosine-weighted sky visibility of
  the floor centre of an infinitely long canyon: the horizon at azimuth phi is atan(2H/W |sin phi|),
  (1/pi) int_0^{2pi} cos^2(h)/2 dphi = (1/2pi) int dphi / (1 + k^2 sin^2 phi) = 1/sqrt(1 + k^2); it
  equals the 2-D crossed-strings view factor of the opening, and the same 2-D formula
  V = (sin b_right - sin b_left) / 2 (angles from the normal, clipped to +-90 deg) gives the
  off-centre and tilted-normal cases.  Tolerance 1e-6 at K = 64: the walk is exact (~1e-13) and the
  K quadrature of that smooth periodic integrand is below 6.4e-8 (H/W = 2);
- cone and ridge of height H: shadow tip at H / tan(elevation) from the crest, to the 5 cm test
  spacing for the exact walk and within one cell for the march at step cell / 2.
Measured speed against error (exact walk against K = 256, one CPU core; mean abs error, us/point):
  bumps terrain, 10 m cells, radius 300 m: K = 4: 1.9e-2, 57; 8: 5.8e-3, 109; 16: 5.2e-4, 198;
  32: 4.8e-5, 417.  Grossglockner DEM, 256 m cells (the default), radius 2 km: K = 4: 6.2e-3, 10;
  8: 1.1e-3, 24; 16: 2.0e-4, 50; 32: 4.6e-5, 112.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.reference.groundtruth import (
    GroundTruthCache,
    Heightfield,
    ambient_occlusion,
    cast_shadow,
    horizon_angles,
    march_distances,
    per_pixel,
    ssao_radius,
)
from shaderkit.renderer.scene.camera import Camera
from shaderkit.renderer.terrain.geo import tile_for_lonlat, tile_vertex_grid, world_to_lat_lon_alt

GROSSGLOCKNER = (47.07386676653372, 12.694470292406267)
CANYON_TOLERANCE = 1e-6  # K = 64: quadrature error <= 6.4e-8 (H/W = 2), the walk is exact to ~1e-13


def _on(hf: Heightfield, x, y) -> np.ndarray:
    x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
    return np.stack([x, y, hf.sample(x, y)], axis=-1)


def _canyon(height: float, width: float = 100.0) -> Heightfield:
    c = width / 200.0
    return Heightfield.from_function(lambda x, y: height * np.clip((np.abs(x) - (width / 2 - c)) / c, 0.0, 1.0),
                                     (-width / 2 - 2 * c, width / 2 + 2 * c), (0.0, c), c, "canyon")


def _canyon_ao(height, width, point_x=0.0, normal=(0.0, 0.0, 1.0), directions=64) -> float:
    hf = _canyon(height, width)
    return float(ambient_occlusion(hf, [[point_x, 0.0, 0.0]], [normal], 50 * width, directions)[0])


@pytest.fixture(scope="module")
def bumps() -> Heightfield:
    rng = np.random.default_rng(7)
    cx, cy = rng.uniform(-1000, 1000, (2, 60))
    amp, sigma = rng.uniform(20, 150, 60), rng.uniform(40, 200, 60)

    def f(x, y):
        return sum(a * np.exp(-((x - u) ** 2 + (y - v) ** 2) / (2 * s * s))
                   for u, v, a, s in zip(cx, cy, amp, sigma))
    return Heightfield.from_function(f, (-1200, 1200), (-1200, 1200), 10.0, "bumps")


@pytest.fixture(scope="module")
def glockner(austria_dem) -> Heightfield:
    return Heightfield.from_dem(austria_dem, *GROSSGLOCKNER, 40000.0)


# ---- analytic heightfields ----------------------------------------------------------------

def test_flat_plane_is_unoccluded_and_never_shadowed():
    hf = Heightfield.from_function(lambda x, y: np.full_like(x, 100.0), (-500, 500), (-500, 500), 10.0)
    rng = np.random.default_rng(1)
    pts = _on(hf, *rng.uniform(-400, 400, (2, 50)))
    ao = ambient_occlusion(hf, pts, hf.normal(pts[:, 0], pts[:, 1]), 50.0, 16)
    assert np.abs(ao - 1.0).max() < 1e-3
    for elevation in (0.01, 1.0, 5.0, 30.0, 60.0, 89.9):
        for azimuth in (0.0, 45.0, 140.0, 270.0):
            assert not cast_shadow(hf, pts, azimuth, elevation).any()
    assert cast_shadow(hf, pts, 140.0, -1.0).all()  # the sun below the horizon: night
    np.testing.assert_array_equal(horizon_angles(hf, pts, [0, 90], 100.0), 0.0)


def test_inclined_plane_tilted_normal_sees_the_whole_hemisphere():
    slope = 0.5  # rises to the east at 26.57 deg
    hf = Heightfield.from_function(lambda x, y: slope * x, (-500, 500), (-500, 500), 10.0)
    pts = _on(hf, *np.random.default_rng(2).uniform(-200, 200, (2, 40)))
    ao = ambient_occlusion(hf, pts, hf.normal(pts[:, 0], pts[:, 1]), 100.0, 32)
    assert np.abs(ao - 1.0).max() < 1e-9
    angle = math.degrees(math.atan(slope))
    assert not cast_shadow(hf, pts, 270.0, 5.0).any()  # the slope faces the western sun
    assert cast_shadow(hf, pts, 90.0, angle - 2.0).all()  # turned away from the eastern sun
    assert not cast_shadow(hf, pts, 90.0, angle + 2.0).any()


@pytest.mark.parametrize("ratio", [0.25, 0.5, 1.0, 2.0])
def test_canyon_floor_centre_matches_closed_form(ratio):
    width = 100.0
    expected = 1.0 / math.sqrt(1.0 + (2.0 * ratio) ** 2)
    assert abs(_canyon_ao(ratio * width, width) - expected) < CANYON_TOLERANCE


def test_canyon_off_centre_and_tilted_normals_match_view_factors():
    width = height = 100.0
    x = width / 4
    right = (width / 2 - x) / math.hypot(width / 2 - x, height)
    left = (width / 2 + x) / math.hypot(width / 2 + x, height)
    assert abs(_canyon_ao(height, width, point_x=x) - (right + left) / 2) < CANYON_TOLERANCE
    # normal tilted by t towards +x: the opening [-(90 - h), 90 - h] from vertical, seen from the normal
    # and clipped to its hemisphere; t > h lets the tangent plane cut the opening (e0 = e_t matters)
    for ratio, tilt in ((1.0, 10.0), (1.0, 30.0), (0.25, 45.0), (0.25, 70.0)):
        h, t = math.atan(2 * ratio), math.radians(tilt)
        upper, lower = min(math.pi / 2 - h - t, math.pi / 2), max(-(math.pi / 2 - h) - t, -math.pi / 2)
        got = _canyon_ao(ratio * width, width, normal=(math.sin(t), 0.0, math.cos(t)))
        assert abs(got - (math.sin(upper) - math.sin(lower)) / 2) < CANYON_TOLERANCE


def test_canyon_terrain_outside_the_ssao_ball_does_not_occlude():
    width = height = 100.0
    radius, k, c = 120.0, 64, width / 200
    hf = _canyon(height, width)
    sin_phi = np.abs(np.sin(2 * math.pi * np.arange(k) / k))[:, None]
    # along each azimuth: the wall ramp from |x| = W/2 - c to W/2, then the plateau at H; inside the
    # sphere a column tops out at sqrt(R^2 - t^2).  Brute force on 20001 points of the ramp, and the
    # plateau's best point is its edge (both min(H, room) and 1/t fall with t)
    with np.errstate(divide="ignore"):
        x = np.linspace(width / 2 - c, width / 2, 20001)[None, :]
        t = x / sin_phi
        profile = np.minimum(height * (x - (width / 2 - c)) / c,
                             np.sqrt(np.maximum(radius ** 2 - t ** 2, 0.0)))
        tangent = np.where(t <= radius, profile / t, 0.0).max(axis=1)
    expected = np.mean(1.0 / (1.0 + np.maximum(tangent, 0.0) ** 2))  # the same K azimuths
    got = ambient_occlusion(hf, [[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]], radius, k)[0]
    assert abs(got - expected) < 1e-6  # measured 7e-8: the brute force samples the ramp every 2.5e-5 m
    assert got > _canyon_ao(height, width) + 0.05  # the unclipped canyon is darker (0.447 vs 0.523)


def test_canyon_quadrature_converges_in_directions():
    errors = [abs(_canyon_ao(100.0, 100.0, directions=k) - 1 / math.sqrt(5)) for k in (4, 8, 16, 32)]
    assert errors == sorted(errors, reverse=True) and errors[-1] < CANYON_TOLERANCE


@pytest.mark.parametrize("shape", ["cone", "ridge"])
@pytest.mark.parametrize("elevation", [10.0, 20.0])
def test_shadow_length_is_height_over_tan_elevation(shape, elevation):
    height, base, cell = 100.0, 200.0, 5.0  # flank slope 0.5 (26.6 deg), steeper than the sun
    if shape == "cone":
        hf = Heightfield.from_function(lambda x, y: height * np.maximum(0, 1 - np.hypot(x, y) / base),
                                       (-250, 800), (-250, 250), cell)
    else:  # infinite in y through edge clamping
        hf = Heightfield.from_function(lambda x, y: height * np.maximum(0, 1 - np.abs(x) / base),
                                       (-250, 800), (0, cell), cell)
    spacing = cell / 100  # the walk is exact: the tip lands within the spacing (the bound asked: 1 cell)
    d = np.arange(base, 790.0, spacing)  # ground east of the crest, the sun in the west
    shadowed = cast_shadow(hf, _on(hf, d, 0.0), 270.0, elevation)
    length = height / math.tan(math.radians(elevation))
    assert abs(d[shadowed].max() - length) <= spacing
    assert shadowed[d < length - spacing].all() and not shadowed[d > length + spacing].any()
    marched = cast_shadow(hf, _on(hf, d, 0.0), 270.0, elevation, step=cell / 2)
    assert abs(d[marched].max() - length) <= cell and not (marched & ~shadowed).any()


def test_sun_above_the_flank_casts_no_ground_shadow():
    hf = Heightfield.from_function(lambda x, y: 100 * np.maximum(0, 1 - np.hypot(x, y) / 200), (-250, 800),
                                   (-250, 250), 5.0)
    d = np.arange(205.0, 790.0, 1.25)
    assert not cast_shadow(hf, _on(hf, d, 0.0), 270.0, 35.0).any()


@pytest.mark.slow
def test_ao_error_falls_as_directions_and_step_refine(bumps):
    rng = np.random.default_rng(3)
    pts = _on(bumps, *rng.uniform(-600, 600, (2, 300)))
    normals = bumps.normal(pts[:, 0], pts[:, 1])
    reference = ambient_occlusion(bumps, pts, normals, 300.0, 256)
    by_k = [np.abs(ambient_occlusion(bumps, pts, normals, 300.0, k) - reference).mean() for k in (4, 8, 16, 32)]
    assert by_k == sorted(by_k, reverse=True) and by_k[0] > 1e-2 and by_k[-1] < 2e-4
    by_step = [np.abs(ambient_occlusion(bumps, pts, normals, 300.0, 32, step=s) - reference).mean()
               for s in (10.0, 5.0, 2.5, 1.25)]
    assert by_step == sorted(by_step, reverse=True) and by_step[-1] > by_k[-1]


def test_marched_horizons_stay_below_the_exact_walk_and_converge(bumps):
    pts = _on(bumps, *np.random.default_rng(4).uniform(-500, 500, (2, 100)))
    az = [0.0, 77.0, 120.0, 240.0]
    exact = horizon_angles(bumps, pts, az, 400.0)
    gaps = []
    for step in (8.0, 1.0, 0.125):  # marched samples are true surface points: never above the exact
        marched = horizon_angles(bumps, pts, az, 400.0, step=step)
        assert marched.shape == (100, 4) and np.all(marched <= exact + 1e-9)
        gaps.append(np.mean(exact - marched))
    assert gaps == sorted(gaps, reverse=True) and gaps[-1] < 1e-2
    ball = horizon_angles(bumps, pts, az, 150.0, ball=True)
    assert np.all(ball >= horizon_angles(bumps, pts, az, 150.0, step=0.5, ball=True) - 1e-9)


def test_march_distances_and_usage_errors():
    np.testing.assert_allclose(march_distances(10.0, 2.5), [2.5, 5.0, 7.5, 10.0])
    t = march_distances(1000.0, 1.0, 0.1)
    assert t[-1] == 1000.0 and np.all(np.diff(t) <= np.maximum(1.0, 0.1 * t[:-1]) + 1e-9)
    assert march_distances(0.0, 1.0).size == 0
    with pytest.raises(UsageError):
        march_distances(10.0, 0.0)
    with pytest.raises(UsageError):
        Heightfield(np.array([[0.0, np.nan], [0.0, 0.0]]), 0.0, 0.0, 1.0)


def test_per_pixel_evaluates_terrain_pixels_only():
    hf = _canyon(100.0)
    rng = np.random.default_rng(5)
    xy = rng.uniform(-45, 45, (4, 5, 2))
    world = np.concatenate([xy, np.zeros((4, 5, 1))], axis=-1)
    mask = rng.random((4, 5)) < 0.6
    truth = per_pixel(hf, world, None, mask, sun=(90.0, 30.0), radius=500.0, directions=8)
    assert np.isnan(truth.ao[~mask]).all() and np.isnan(truth.shadow[~mask]).all()
    pts = _on(hf, xy[mask][:, 0], xy[mask][:, 1])
    np.testing.assert_array_equal(truth.ao[mask], ambient_occlusion(hf, pts, hf.normal(pts[:, 0], pts[:, 1]),
                                                                    500.0, 8))
    np.testing.assert_array_equal(truth.shadow[mask], cast_shadow(hf, pts, 90.0, 30.0))
    assert per_pixel(hf, world, None, mask).ao.shape == (4, 5)  # nothing asked: all NaN
    np.testing.assert_allclose(ssao_radius([0.0, 1000.0]), [20.0, 120.0])


# ---- the real DEM -------------------------------------------------------------------------

def test_dem_heightfield_interpolates_the_dem(austria_dem, glockner):
    frame = glockner.frame
    n = glockner.shape[0] // 2
    assert glockner.sample(0.0, 0.0) == glockner.heights[n, n]
    row = (austria_dem.north - GROSSGLOCKNER[0]) / austria_dem.cell_lat - 0.5
    col = (GROSSGLOCKNER[1] - austria_dem.west) / austria_dem.cell_lon - 0.5
    around = austria_dem.heights[int(row):int(row) + 2, int(col):int(col) + 2]
    assert around.min() - 1e-3 <= glockner.heights[n, n] <= around.max() + 1e-3
    local = np.array([[1234.5, -987.0, 2500.0]])
    np.testing.assert_allclose(frame.world_to_local(frame.local_to_world(local)), local, atol=1e-6)
    assert frame.scale == pytest.approx(math.cos(math.radians(GROSSGLOCKNER[0])))


def test_tile_heightfield_is_the_renderers_vertices(austria_source, glockner):
    zoom = austria_source.max_zoom
    tiles = Heightfield.from_tiles(austria_source, *GROSSGLOCKNER, 20000.0, zoom)
    frame = tiles.frame
    tile = tile_for_lonlat(GROSSGLOCKNER[1], GROSSGLOCKNER[0], zoom)
    xs, ys = tile_vertex_grid(tile)  # Mercator vertices, row 0 = north
    local = frame.world_to_local(np.stack([xs, ys, np.zeros_like(xs)], axis=-1))
    np.testing.assert_allclose(tiles.sample(local[..., 0], local[..., 1]),
                               austria_source.fetch(tile).heights_m(), atol=1e-6)
    rng = np.random.default_rng(8)
    x, y = rng.uniform(-15000, 15000, (2, 20000))
    assert np.mean(np.abs(tiles.sample(x, y) - glockner.sample(x, y))) < 5.0  # measured 1.9 m
    pts_t, pts_d = _on(tiles, x[:2000], y[:2000]), _on(glockner, x[:2000], y[:2000])
    fractions = [cast_shadow(hf, p, 140.0, 10.0).mean() for hf, p in ((tiles, pts_t), (glockner, pts_d))]
    assert abs(fractions[0] - fractions[1]) < 0.05


def test_dem_low_sun_shadows_more_than_high_sun(glockner):
    g = np.linspace(-10000, 10000, 41)
    pts = _on(glockner, *np.meshgrid(g, g))
    pts = pts.reshape(-1, 3)
    low, high = (cast_shadow(glockner, pts, 140.0, e).mean() for e in (5.0, 60.0))
    assert low > 0.2 and high < low
    ao = ambient_occlusion(glockner, pts, glockner.normal(pts[:, 0], pts[:, 1]), 2000.0, 16)
    assert 0.0 < ao.min() < 0.95 and ao.max() <= 1.0


def test_dem_per_pixel_is_deterministic_and_cache_round_trip_is_exact(glockner, tmp_path):
    frame = glockner.frame
    rng = np.random.default_rng(6)
    local = _on(glockner, *rng.uniform(-8000, 8000, (2, 6, 7)))
    world = frame.local_to_world(local)
    mask = rng.random((6, 7)) < 0.8
    radius = ssao_radius(rng.uniform(500, 20000, (6, 7)))
    first = per_pixel(glockner, world, None, mask, sun=(140.0, 12.0), radius=radius)
    second = per_pixel(glockner, world, None, mask, sun=(140.0, 12.0), radius=radius)
    for a, b in zip(first, second):
        assert a.tobytes() == b.tobytes()
    direct = ambient_occlusion(glockner, local[mask], glockner.normal(local[mask][:, 0], local[mask][:, 1]),
                               radius[mask] * np.cos(np.radians(world_to_lat_lon_alt(world[mask])[:, 0])), 16)
    np.testing.assert_allclose(first.ao[mask], direct, atol=1e-9)

    cache = GroundTruthCache(tmp_path / "gt")
    calls = []

    def compute():
        calls.append(1)
        return first._asdict()
    scene = glockner.fingerprint()
    got = cache.get_or_compute(scene, "view-a", (140.0, 12.0), radius, 16, compute)
    again = GroundTruthCache(tmp_path / "gt").get_or_compute(scene, "view-a", (140.0, 12.0), radius, 16, compute)
    assert len(calls) == 1
    for name in ("shadow", "ao"):
        assert again[name].tobytes() == got[name].tobytes() == getattr(first, name).tobytes()
    other = GroundTruthCache.key_text(scene, "view-a", (140.0, 12.5), radius, 16)
    assert other != GroundTruthCache.key_text(scene, "view-a", (140.0, 12.0), radius, 16)
    assert cache.load(other) is None
    view = Camera(frame.local_to_world([0.0, -3000.0, 4000.0]), frame.local_to_world([0.0, 0.0, 3000.0]), (64, 48))
    moved = Camera(view.position + [0.0, 0.0, 1e-6], view.target, (64, 48))
    assert GroundTruthCache.key_text(scene, view, None, 20.0, 16) != GroundTruthCache.key_text(scene, moved, None,
                                                                                                20.0, 16)
    with pytest.raises(UsageError):
        GroundTruthCache.key_text(scene, object(), None, 20.0, 16)
