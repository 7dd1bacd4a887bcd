"""Cast shadows, per method (cascaded shadow maps, ray marching the heightmap), on analytic DEMs.

The shadow term is read per pixel with ``RenderSettings.shadow_readout`` (compose writes
(term, term, 1) on terrain, 0 on the sky), so no case depends on the brightness contrast of the
lit and the unlit render.  Scenes are DEM rasters made from functions (terrain.dem.dem_from_arrays
-> DemTileSource) and expectations are closed forms:

- a plateau 200 m high with a flat top and 45 deg flanks, sun from the south at elevation e: the
  shadow on the plain north of it ends H / tan(e) north of the top's north edge;
- a flat plane (and a sun-facing wall 50 km away, in the same frame) is never shadowed with the
  sun at 1, 3, 5 deg (acne: CSM_BIAS_FIX; 0 keeps the original's, a strict xfail);
- the plateau's crest seen against the sky, sun behind the camera: lit;
- sun at the zenith: no shadow anywhere;
- sun 3 deg below the horizon: everything shadowed (CSM_HORIZON_FIX; 0 keeps the original bug).

Tolerances, each with its reason, are in TOLERANCES.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .pipeline_support import SHADOW_METHODS, analytic_dem, gl_ok, shared_cache  # noqa: F401

LAT0, LON0 = 47.0, 11.0
SIZE = (192, 108)
SHADOWS = SHADOW_METHODS
ORIGINAL_BIAS = {"csm-original-bias": {**SHADOWS["csm"], "csm_bias_fix": False}}
PLATEAU_H, PLATEAU_HALF = 200.0, 200.0  # height, half-width of the flat top (north edge at y = 200 m)
TOLERANCES = {
    "flat_shadowed_max": 0.001,  # fraction of flat-plane pixels shadowed (acne), the bound
    "silhouette_shadowed_max": 0.0,  # crest pixels next to the sky that read shadowed
    "zenith_shadowed_max": 0.0,      # any terrain pixel shadowed with the sun overhead
    "below_horizon_lit_max": 0.0,    # any terrain pixel not fully shadowed, sun 3 deg below
    # shadow end vs the closed form: one shadow texel / heightmap cell projected on the ground
    # along the sun (texel / sin e for CSM, cell for the ray march), plus one mesh cell (tile
    # width / 64) of the tile holding the top's edge at x = 0: the mesh and the heightmap both
    # sample the edge (a kink) on that grid, so its position is known to that much
}


# -- scenes -----------------------------------------------------------------------------------
def _dem(f, half_lon: float, half_lat: float, cell_deg: float, name: str):
    return analytic_dem(f, LAT0, LON0, half_lon, half_lat, cell_deg, name)


def _plateau(x, y):
    """1000 m plain; an east-west plateau 200 m high, flat top |y| < 200 m, 45 deg flanks."""
    return 1000.0 + np.clip(PLATEAU_H - np.maximum(np.abs(y) - PLATEAU_HALF, 0.0), 0.0, None) + 0.0 * x


def _pipeline(gl_context, cache, dem):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    return Pipeline(gl_context, DemTileSource(dem), cache=cache)


def _plain_and_far_wall(x, y):
    """A plane at 500 m; 50 km north of the low camera (at y = -100 km) a south-facing wall rises
    5 km over 10 km (26.6 deg): near a flat-world horizon every row holds ~50-250 m of the plane,
    the wall puts a dozen rows at 50-60 km into the same frame as the plane 1 m away."""
    return 500.0 + 5000.0 * np.clip((y + 50000.0) / 10000.0, 0.0, 1.0) + 0.0 * x


@pytest.fixture(scope="module")
def flat(gl_context, shared_cache):  # noqa: F811
    p = _pipeline(gl_context, shared_cache, _dem(_plain_and_far_wall, 1.7, 1.2, 0.01, "plain and far wall"))
    yield p
    p.release()


@pytest.fixture(scope="module")
def plateau(gl_context, shared_cache):  # noqa: F811
    p = _pipeline(gl_context, shared_cache, _dem(_plateau, 0.06, 0.045, 0.0001, "plateau"))
    yield p
    p.release()


def _world(x, y, alt):
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS, lat_lon_alt_to_world

    lat = LAT0 + math.degrees(y / EARTH_RADIUS)
    lon = LON0 + math.degrees(x / (EARTH_RADIUS * math.cos(math.radians(LAT0))))
    return lat_lon_alt_to_world(lat, lon, alt)


def _local(world):
    """(..., 3) world -> local x, y metres from (LAT0, LON0) and altitude (inverse of _world)."""
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS, world_to_lat_lon_alt

    lat, lon, alt = np.moveaxis(world_to_lat_lon_alt(world), -1, 0)
    y = np.radians(lat - LAT0) * EARTH_RADIUS
    x = np.radians(lon - LON0) * EARTH_RADIUS * math.cos(math.radians(LAT0))
    return x, y, alt


def _camera(eye, target, fov=60.0):
    from shaderkit.renderer.scene.camera import Camera

    return Camera(_world(*eye), _world(*target), SIZE, fov)


def _settings(elevation, azimuth=180.0, **kw):
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.scene.sun import light_direction

    light = tuple(float(v) for v in light_direction(azimuth, 90.0 - elevation)) + (0.0,)
    return RenderSettings(sun_light_dir=light, shadow_readout=True, **kw)


def _term(pipeline, camera, settings):
    """(shadow term 0..1, terrain mask, camera-relative positions) from the readout."""
    img = pipeline.render(camera, settings).image
    pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    return img[..., 0] / 255.0, img[..., 2] == 255, pos


def _ground_resolution(pipeline, method, camera, settings, mask, pos) -> float:
    """Metres on the ground, along the sun, of one shadow texel (CSM: the coarsest cascade any
    pixel of ``mask`` uses, texel / sin e) or one heightmap cell (ray march)."""
    if method == "raymarch":
        b = pipeline.heightmap.bounds
        return (b[2] - b[0]) / (settings.heightmap_size - 1)
    from shaderkit.renderer.gpu.shadows import CASCADE_PLANES, shadow_config

    light = settings.sun_light_dir
    cfg = shadow_config(camera, light, settings.shadow_cascades, settings.shadow_map_size)
    depth = -(pos[..., :3] @ camera.view_rotation()[:3, :3].T)[..., 2]
    layers = np.searchsorted(np.asarray(CASCADE_PLANES[1:]), depth[mask], side="right")
    worst = 0.0
    for layer in np.unique(layers):
        m = cfg["light_space_view_proj_matrix"][layer]
        texel = 2.0 / settings.shadow_map_size / min(abs(m[0, 0]), abs(m[1, 1]))  # light-box metres
        worst = max(worst, texel)
    elevation = math.asin(-light[2])
    return worst / math.sin(elevation)


# -- (a) shadow length ---------------------------------------------------------------------------
@pytest.mark.parametrize("method", sorted(SHADOWS))
@pytest.mark.parametrize("elevation", [15.0, 30.0])
def test_plateau_shadow_ends_height_over_tan_elevation_north_of_its_edge(gl_ok, plateau, method, elevation):
    camera = _camera((0.0, -300.0, 3500.0), (0.0, 700.0, 1000.0))
    settings = _settings(elevation, **SHADOWS[method])
    term, terrain, pos = _term(plateau, camera, settings)
    x, y, alt = _local(pos[..., :3] + np.asarray(camera.position, dtype=np.float64))
    edge = PLATEAU_HALF
    end = edge + PLATEAU_H / math.tan(math.radians(elevation))
    # the plain north of the plateau (its back-facing north flank has n.l < 0: no direct light
    # either way, and the CSM bias lets its PCF term drop below 0.5 there), away from the DEM's ends
    strip = terrain & (np.abs(x) < 300.0) & (y > edge + PLATEAU_H) & (y < end + 400.0) & (alt < 1001.0)
    assert strip.sum() > 50 and y[strip].max() > end + 100.0
    shadowed = term > 0.5
    wrong = strip & (shadowed != (y < end))
    miss = float(np.abs(y[wrong] - end).max()) if wrong.any() else 0.0
    res = _ground_resolution(plateau, method, camera, settings, strip, pos)
    from shaderkit.renderer.terrain.geo import tile_bounds, tile_width

    wx, wy, _ = _world(0.0, edge, 1000.0)
    zoom = min(t.z for t in plateau.last_frame.tiles
               if (b := tile_bounds(t)).xmin <= wx <= b.xmax and b.ymin <= wy <= b.ymax)
    mesh_cell = tile_width(zoom) / 64 * math.cos(math.radians(LAT0))
    tol = res + mesh_cell
    print(f"{method} e={elevation}: end {end:.1f} m, worst misclassified {miss:.2f} m, "
          f"resolution {res:.2f} m, mesh cell {mesh_cell:.2f} m, tolerance {tol:.2f} m")
    assert miss <= tol, (method, elevation, miss, tol)


# -- (b) acne on a flat plane at low sun -----------------------------------------------------------
@pytest.mark.parametrize("method", [pytest.param("csm-original-bias", marks=pytest.mark.xfail(
    reason="the original's bias (CSM_BIAS_FIX 0): 43 % (5 deg) to 84 % (1 deg) of the plane reads shadowed "
           "(PCF term up to 6/9): the 3 x 3 PCF compares one receiver depth with texels 1-1.4 texels away, "
           "and on a plane tilted towards the light the map depth changes by texel / tan(e) per texel (57 "
           "texels at 1 deg), far beyond the distance-scaled bias", strict=True)), "csm", "raymarch"])
@pytest.mark.parametrize("elevation", [1.0, 3.0, 5.0])
def test_flat_plane_is_not_shadowed_at_a_low_sun(gl_ok, flat, method, elevation):
    """0.7 m above the plane, pitched 15 deg down, the sun from the south-east: nothing in view can
    be shadowed (the wall's shadow falls north of it), from the plane 1 m away to the sun-facing
    wall 50-60 km away, in one frame."""
    camera = _camera((0.0, -100000.0, 500.7), (0.0, -99000.0, 500.7 - 1000.0 * math.tan(math.radians(15.0))))
    term, terrain, pos = _term(flat, camera, _settings(elevation, 135.0, **{**SHADOWS, **ORIGINAL_BIAS}[method]))
    within = terrain & (pos[..., 3] < 100000.0)
    assert within.sum() > 5000
    x, y, alt = _local(pos[..., :3] + np.asarray(camera.position, dtype=np.float64))
    metres = np.sqrt(x ** 2 + (y + 100000.0) ** 2 + (alt - 500.7) ** 2)[within]  # world units are Mercator
    assert metres.min() < 1.5 and ((metres > 50000.0) & (metres < 60000.0)).sum() > 500  # 1 m, 50 km: one frame
    fraction = float((term[within] > 0.5).mean())
    print(f"{method} e={elevation}: shadowed fraction {fraction:.5f}, max term {term[within].max():.3f}")
    assert fraction <= TOLERANCES["flat_shadowed_max"], (method, elevation, fraction)


# -- (c) silhouettes against the sky ---------------------------------------------------------------
@pytest.mark.parametrize("method", sorted(SHADOWS))
def test_crest_against_the_sky_is_not_shadowed(gl_ok, plateau, method):
    """Low camera south of the plateau, looking north at its sun-facing flank; the top's south edge
    and the top are the skyline; the sun (30 deg, from the south) is behind the camera."""
    camera = _camera((300.0, -1500.0, 1100.0), (0.0, 0.0, 1180.0))
    term, terrain, pos = _term(plateau, camera, _settings(30.0, **SHADOWS[method]))
    sky = ~terrain
    # terrain pixels with sky right above them (rows run top to bottom)
    skyline = terrain.copy()
    skyline[1:] &= sky[:-1]
    skyline[0] = False
    assert skyline.sum() > 100 and sky.mean() > 0.2
    x, y, alt = _local(pos[..., :3] + np.asarray(camera.position, dtype=np.float64))
    assert np.all(alt[skyline] > 1000.0 + PLATEAU_H - 20.0)  # it is the crest, not the DEM's far end
    fraction = float((term[skyline] > 0.5).mean())
    print(f"{method}: {skyline.sum()} skyline pixels, shadowed fraction {fraction:.4f}, "
          f"max term {term[skyline].max():.3f}; whole flank shadowed {(term[terrain] > 0.5).mean():.4f}")
    assert fraction <= TOLERANCES["silhouette_shadowed_max"], (method, fraction)
    assert (term[terrain] > 0.5).mean() <= 0.001  # nothing in view can be in shadow


# -- (d) zenith --------------------------------------------------------------------------------
@pytest.mark.parametrize("method", sorted(SHADOWS))
def test_sun_at_the_zenith_casts_no_shadow(gl_ok, plateau, method):
    camera = _camera((1500.0, -1200.0, 2200.0), (0.0, 300.0, 1000.0))
    term, terrain, _ = _term(plateau, camera, _settings(90.0, **SHADOWS[method]))
    assert terrain.mean() > 0.5
    fraction = float((term[terrain] > 0.5).mean())
    print(f"{method}: shadowed fraction {fraction:.5f}, max term {term[terrain].max():.3f}")
    assert fraction <= TOLERANCES["zenith_shadowed_max"], (method, fraction)


# -- below the horizon -----------------------------------------------------------------------
@pytest.mark.parametrize("method", sorted(SHADOWS))
def test_sun_below_the_horizon_reads_shadowed_everywhere(gl_ok, plateau, method):
    camera = _camera((1500.0, -1200.0, 2200.0), (0.0, 300.0, 1000.0))
    term, terrain, _ = _term(plateau, camera, _settings(-3.0, **SHADOWS[method]))
    assert terrain.mean() > 0.5
    lit = float((term[terrain] < 1.0).mean())
    print(f"{method}: not fully shadowed {lit:.5f}")
    assert lit <= TOLERANCES["below_horizon_lit_max"], (method, lit)


def test_the_original_csm_lets_a_sun_below_the_horizon_light_terrain(gl_ok, plateau):
    """CSM_HORIZON_FIX 0 keeps the original: the map holds the terrain's underside only, so the
    receiver's own surface (inside the bias) and tiles outside the frame's set let pixels through."""
    camera = _camera((1500.0, -1200.0, 2200.0), (0.0, 300.0, 1000.0))
    term, terrain, _ = _term(plateau, camera, _settings(-3.0, **{**SHADOWS["csm"], "csm_horizon_fix": False}))
    lit = float((term[terrain] < 0.5).mean())
    print(f"original csm: lit fraction {lit:.4f}")
    assert lit > 0.005
