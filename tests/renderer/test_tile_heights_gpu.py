"""The geometry pass's world z against float64: a flat DEM drawn at 0, 47, 70 and 80 deg latitude.

World z = altitude / cos(lat) (Web Mercator's scale), lat from the vertex's world y.  The tile
vertex stage gets 1 / cos(lat) as cosh(y pi / S) (tile_geometry.glsl): GPU atan and cos are loose
by specification.  Measured here (llvmpipe), max relative error over the frame: lat 0/47/70/80 deg
2.8e-7/3.8e-7/3.7e-7/5.8e-7 with cosh; with the former atan(exp()) then cos 2.8e-7/2.2e-6/
6.1e-6/1.75e-5 (2.5 km altitude at 80 deg: 0.25 world units).  The bound leaves room for the
float32 subtraction of the camera's z and the rasteriser's interpolation (~1e-7 each).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .pipeline_support import analytic_dem, gl_ok, shared_cache  # noqa: F401

ALTITUDE = 2500.0
MAX_RELATIVE = 1e-6


@pytest.mark.parametrize("lat0", [0.0, 47.0, 70.0, 80.0])
def test_world_z_is_altitude_over_cos_lat(gl_ok, gl_context, shared_cache, lat0):  # noqa: F811
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.demtiles import DemTileSource
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world, world_to_lat_lon_alt

    half_lon = 0.05 / math.cos(math.radians(lat0))  # ~5.5 km each way at every latitude
    dem = analytic_dem(lambda x, y: np.full_like(x * y, ALTITUDE), lat0, 11.0, half_lon, 0.05, 0.001, f"flat {lat0}")
    pipeline = Pipeline(gl_context, DemTileSource(dem), cache=shared_cache)
    try:
        eye = lat_lon_alt_to_world(lat0 - 0.02, 11.0, ALTITUDE + 1500.0)
        camera = Camera(eye, lat_lon_alt_to_world(lat0 + 0.01, 11.0, ALTITUDE), (96, 54), 60.0)
        pipeline.render(camera, RenderSettings(curtain_mode=0))  # curtains hang below the surface
        pos = pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    finally:
        pipeline.release()
    world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
    lat, lon, _ = np.moveaxis(world_to_lat_lon_alt(world), -1, 0)
    inside = (np.abs(lat - lat0) < 0.045) & (np.abs(lon - 11.0) < 0.9 * half_lon)  # the DEM's, not beyond its edge
    terrain = (pos[..., 3] > 0) & inside
    assert terrain.mean() > 0.3
    expected = ALTITUDE / np.cos(np.radians(lat))
    rel = np.abs(world[..., 2] - expected)[terrain] / expected[terrain]
    print(f"lat {lat0}: max relative world-z error {rel.max():.2e}, median {np.median(rel):.1e}")
    assert rel.max() <= MAX_RELATIVE, (lat0, rel.max())
    assert math.isfinite(rel.max())
