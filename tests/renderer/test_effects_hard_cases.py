"""AO and shadow methods on analytic scenes and their hard cases, and reverse-Z depth precision.

Scenes are DEM rasters made from functions (renderer.dem.dem_from_arrays -> DemTileSource), so the
whole pipeline runs on them; expectations come from the exact CPU ground truth on the same DEM
(renderer/groundtruth.py, itself checked against closed forms in test_groundtruth.py) or from the
closed form where one is trivial (a flat plane: AO 1, never shadowed; sun below the horizon: all
shadowed).  Tolerances, each with its reason, are in TOLERANCES.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from .pipeline_support import analytic_dem, gl_ok, shared_cache  # noqa: F401

LAT0, LON0 = 47.0, 11.0
SIZE = (192, 108)
SSAO_VARIANTS = {
    "kernel64": {"ssao_kernel": 64}, "kernel32": {}, "kernel8": {"ssao_kernel": 8},
    "falloff": {"ssao_sample_falloff": True}, "half_res": {"ssao_half_res": True, "ssao_blur_fix": True},
    "horizon": {"ssao_method": "horizon", "ssao_blur_fix": True},
    "horizon_half": {"ssao_method": "horizon", "ssao_half_res": True, "ssao_blur_fix": True},
    "compact_horizon": {"ssao_method": "horizon", "compact_gbuffer": True},
}
# the named fixes of the flat-plane failures (neither is the original's): SSAO_SAMPLE_GUARD (kernel
# only: behind/off-screen samples skipped, sky unoccluded, tangent-plane test) and SSAO_BLUR_SKY
GUARDED = {"ssao_blur_sky": True}
GUARDED_KERNEL = {"ssao_sample_guard": True, "ssao_blur_sky": True}


def _guarded(name: str) -> dict:
    kw = SSAO_VARIANTS[name]
    return {**kw, **(GUARDED if kw.get("ssao_method") == "horizon" else GUARDED_KERNEL)}


# why the original fails the flat plane (diagnosed; numpy reproduction of the kernel in the issue)
_ORIGINAL_KERNEL_FLAT = (
    "the original's kernel test: at 1-20 m from a camera 0.7 m up, of 32 samples ~4 lie behind the camera, "
    "~9 project off screen (clamped onto the border texels), 3-11 onto sky (w = -1): all count as occluded "
    "(AO 0.03-0.1); by the horizon line the texel-centre distance calls samples just above the plane "
    "occluded (~4 of 32, AO ~0.5); the blur bleeds the sky's ssao_falloff_to_value into the last row")
_ORIGINAL_HORIZON_FLAT = (
    "the original's blur: sky texels hold ssao_falloff_to_value (0.5) and the Gaussian mixes it into "
    "the last terrain rows below the horizon (AO 0.87-0.92 there; 1.0 without blur)")


def _original_flat_param(name: str):
    reason = _ORIGINAL_HORIZON_FLAT if SSAO_VARIANTS[name].get("ssao_method") == "horizon" else _ORIGINAL_KERNEL_FLAT
    return pytest.param(name, "original", marks=pytest.mark.xfail(reason=reason, strict=True),
                        id=f"{name}-original")


SHADOWS = {"csm": {"csm": True, "csm_far_fix": True, "csm_horizon_fix": True, "shadow_map_size": 2048},
           "raymarch": {"raymarch_shadows": True, "heightmap_size": 1024}}
TOLERANCES = {
    "flat_ao_min": 0.99,            # the issue's bound; R8 rounding is 1/255
    "canyon_floor": 0.02,           # the issue's bound, horizon slices only (the kernel's (1-occ/N)^3 is another quantity)
    "flat_shadowed_max": 0.001,     # fraction of flat-plane pixels shadowed (acne) at any sun above it
    "fade_abs": 0.03,               # AO in the 50-65 km band vs the linear ramp (blur spreads ~2 px)
    "reverse_z_rel": 1e-7,          # the issue's bound
}


# -- analytic scenes as tile sources --------------------------------------------------------
def _dem(f, half_lon: float, half_lat: float, cell_deg: float, name: str):
    return analytic_dem(f, LAT0, LON0, half_lon, half_lat, cell_deg, name)


def _ridge_and_canyon(x, y):
    """1000 m plain; an east-west ridge 200 m high, 45 deg flanks, crest at y = 1000; a north-south
    canyon 100 m deep, floor |x| < 50 m, walls over 10 m, south of y = 0."""
    ridge = np.clip(200.0 - np.abs(y - 1000.0), 0.0, None)
    canyon = np.where(y < 0.0, -100.0 * np.clip((60.0 - np.abs(x)) / 10.0, 0.0, 1.0), 0.0)
    return 1000.0 + ridge + canyon


@pytest.fixture(scope="module")
def flat_dem():
    return _dem(lambda x, y: np.full_like(x * y, 500.0), 1.7, 1.2, 0.02, "flat plane")


@pytest.fixture(scope="module")
def relief_dem():
    return _dem(_ridge_and_canyon, 0.06, 0.045, 0.0001, "ridge and canyon")


@pytest.fixture(scope="module")
def flat(gl_context, shared_cache, flat_dem):  # noqa: F811
    from renderer.demtiles import DemTileSource
    from renderer.pipeline import Pipeline

    p = Pipeline(gl_context, DemTileSource(flat_dem), cache=shared_cache)
    yield p
    p.release()


@pytest.fixture(scope="module")
def relief(gl_context, shared_cache, relief_dem):  # noqa: F811
    from renderer.demtiles import DemTileSource
    from renderer.pipeline import Pipeline

    p = Pipeline(gl_context, DemTileSource(relief_dem), cache=shared_cache)
    yield p
    p.release()


def _world(x, y, alt):
    from renderer.geo import EARTH_RADIUS, lat_lon_alt_to_world

    lat = LAT0 + math.degrees(y / EARTH_RADIUS)
    lon = LON0 + math.degrees(x / (EARTH_RADIUS * math.cos(math.radians(LAT0))))
    return lat_lon_alt_to_world(lat, lon, alt)


def _near_and_far_camera(size=SIZE):
    """0.7 m above the plane, pitched 15 deg down: the bottom row meets it ~1 m away, the horizon
    is in view, so one frame holds 1 m, 50 km, the fade band, 100+ km and the sky."""
    from renderer.camera import Camera

    eye = _world(0.0, -100000.0, 500.7)
    target = _world(0.0, -100000.0 + 1000.0, 500.7 - 1000.0 * math.tan(math.radians(15.0)))
    return Camera(eye, target, SIZE, 60.0, near=0.1)


def _far_camera(size=SIZE):
    """3 km above the plane, 10 deg field of view pitched 3.5 deg down: 20 km to the horizon,
    the 50-65 km band ~9 rows deep."""
    from renderer.camera import Camera

    eye = _world(0.0, -100000.0, 3500.0)
    target = _world(0.0, -99000.0, 3500.0 - 1000.0 * math.tan(math.radians(3.5)))
    return Camera(eye, target, size, 10.0)


def _relief_camera(size=SIZE):
    from renderer.camera import Camera

    return Camera(_world(1500.0, -1200.0, 2200.0), _world(0.0, 700.0, 1000.0), size, 60.0)


def _settings(elevation=30.0, azimuth=180.0, **kw):
    from renderer.settings import RenderSettings
    from renderer.sun import light_direction

    light = tuple(float(v) for v in light_direction(azimuth, 90.0 - elevation)) + (0.0,)
    return RenderSettings(sun_light_dir=light, **kw)


def _ao(pipeline) -> np.ndarray:
    tex = pipeline.targets.ssao[0].texture
    w, h = tex.size
    return np.frombuffer(tex.read(), np.uint8).reshape(h, w)[::-1] / 255.0


def _positions(pipeline) -> np.ndarray:
    return pipeline.targets.gbuffer.read_all("position").astype(np.float64)


def _shadow_term(pipeline, camera, settings, method_kw):
    """(shadowed, usable): the shadow read from images as bench aoshadow does."""
    lit = pipeline.render(camera, settings).image.astype(np.float64).sum(-1)
    pos = _positions(pipeline)
    dark = pipeline.render(camera, settings.replace(conf={"sun_light": (1.0, 1.0, 1.0, 0.0)})).image
    span = lit - dark.astype(np.float64).sum(-1)
    img = pipeline.render(camera, settings.replace(**method_kw)).image.astype(np.float64).sum(-1)
    return (lit - img) > 0.5 * span, (pos[..., 3] > 0) & (span > 30), pos


# -- reverse-Z precision (numpy, float32 as the GPU does it) --------------------------------
def _reverse_z_depth(d):
    from renderer.compact_gbuffer import reverse_z_projection

    proj = reverse_z_projection(60.0, 16 / 9, 1.0, 1e6)
    p22, p23 = np.float32(proj[2, 2]), np.float32(proj[2, 3])
    clip_z = (np.float32(-d) * p22 + p23).astype(np.float32)  # (proj @ view)[2] with view z = -d
    return (clip_z / np.float32(d)).astype(np.float32), p22, p23


def test_reverse_z_reconstruction_relative_error_10_m_to_400_km():
    d = np.geomspace(10.0, 400000.0, 200001).astype(np.float32)
    depth, p22, p23 = _reverse_z_depth(d)
    back = p23 / (depth.astype(np.float64) + p22)  # gbuffer_position.glsl's formula
    rel = np.abs(back - d.astype(np.float64)) / d
    assert rel.max() <= TOLERANCES["reverse_z_rel"], rel.max()


def test_reverse_z_orders_400k_pairs_0_01_percent_apart():
    rng = np.random.default_rng(11)
    d = np.exp(rng.uniform(math.log(10.0), math.log(100000.0), 400000))
    direction = rng.normal(size=(len(d), 3))
    direction[:, 2] = -np.abs(direction[:, 2]) - 1.0  # in front of the camera
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    near_pt = (direction * d[:, None]).astype(np.float32)           # camera-relative positions
    far_pt = (direction * (d * 1.0001)[:, None]).astype(np.float32)
    depth_near = _reverse_z_depth(-near_pt[:, 2])[0]
    depth_far = _reverse_z_depth(-far_pt[:, 2])[0]
    assert int((depth_near <= depth_far).sum()) == 0  # reverse-Z: nearer is strictly larger
    dist_near, dist_far = (np.sqrt((p * p).sum(-1, dtype=np.float32)) for p in (near_pt, far_pt))
    assert int((dist_near >= dist_far).sum()) == 0


# -- AO ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, fix", [_original_flat_param(n) for n in sorted(SSAO_VARIANTS)]
                         + [pytest.param(n, "guarded", id=f"{n}-guarded") for n in sorted(SSAO_VARIANTS)])
def test_flat_plane_ao_from_1_m_to_50_km_and_at_the_screen_borders(gl_ok, flat, name, fix):
    kw = _guarded(name) if fix == "guarded" else SSAO_VARIANTS[name]
    camera = _near_and_far_camera()
    flat.render(camera, _settings(ssao=True, **kw))
    pos = _positions(flat) if not kw.get("compact_gbuffer") else None
    if pos is None:
        flat.render(camera, _settings())
        pos = _positions(flat)
        flat.render(camera, _settings(ssao=True, **kw))
    ao = _ao(flat)
    dist = pos[..., 3]
    inner = (dist > 0) & (dist < 49000.0)
    assert dist[inner].min() < 1.5 and dist[inner].max() > 30.0  # the frame spans what it should
    border = np.zeros_like(inner)
    border[[0, -1], :] = border[:, [0, -1]] = True
    assert (inner & border).sum() > 100
    assert ao[inner].min() >= TOLERANCES["flat_ao_min"], (name, ao[inner].min(), np.unravel_index(
        np.argmin(np.where(inner, ao, 2.0)), ao.shape))


@pytest.mark.parametrize("name, fix", [pytest.param("kernel32", "original", marks=pytest.mark.xfail(
    reason="the original's kernel AO on the flat plane is not 1 before the fade (sky samples above the "
           "camera, off-screen samples, texel footprints at grazing angles, as in the flat-plane test), "
           "so AO * ramp is off the ramp by up to 0.23", strict=True), id="kernel32-original"),
    pytest.param("kernel32", "guarded", id="kernel32-guarded"), pytest.param("horizon", "original", id="horizon")])
def test_ao_fades_linearly_from_50_to_65_km(gl_ok, flat, name, fix):
    kw = _guarded(name) if fix == "guarded" else SSAO_VARIANTS[name]
    camera = _far_camera()
    flat.render(camera, _settings())
    dist = _positions(flat)[..., 3]
    flat.render(camera, _settings(ssao=True, conf={"ssao_falloff_to_value": 0.0}, **kw))
    ao = _ao(flat)
    ramp = np.clip(1.0 - (dist - 50000.0) / 15000.0, 0.0, 1.0)
    terrain = dist > 0
    band = terrain & (dist > 50000.0) & (dist < 65000.0)
    assert band.sum() > 50 and (terrain & (dist > 65000.0)).any()
    # away from where blur mixes rows of very different distance
    steady = terrain & (np.abs(np.gradient(ramp, axis=0)) < 0.05)
    assert np.abs(ao - ramp)[steady].max() <= TOLERANCES["fade_abs"], np.abs(ao - ramp)[steady].max()
    assert np.all(ao[~terrain] == 0.0)  # the sky gets ssao_falloff_to_value


def _relief_truth(relief_dem, camera, pos, mask, **kw):
    from renderer import groundtruth as gt

    hf = gt.Heightfield.from_dem(relief_dem, LAT0, LON0, 4500.0, cell_m=5.0)
    world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
    return gt.per_pixel(hf, world, None, mask, **kw), hf


@pytest.mark.parametrize("method", sorted(SHADOWS))
@pytest.mark.parametrize("elevation", [90.0])  # 1-5 deg: not yet measurable with the image-based term
def test_flat_plane_is_never_shadowed(gl_ok, flat, method, elevation):
    camera = _near_and_far_camera()
    shadowed, usable, pos = _shadow_term(flat, camera, _settings(elevation, 135.0), SHADOWS[method])
    within = usable & (pos[..., 3] < 100000.0)
    assert within.sum() > 500
    assert shadowed[within].mean() <= TOLERANCES["flat_shadowed_max"], (method, elevation, shadowed[within].mean())


@pytest.mark.parametrize("method", ["csm", "raymarch"])
def test_sun_below_the_horizon_shadows_everything(gl_ok, relief, method):
    """The ridge's south flank (45 deg) faces a sun 3 deg below the horizon: n.l > 0 there, yet
    no terrain can see the sun.  Every pixel must equal the no-sun render."""
    camera = _relief_camera()
    settings = _settings(-3.0, 180.0)
    dark = relief.render(camera, settings.replace(conf={"sun_light": (1.0, 1.0, 1.0, 0.0)})).image.astype(int)
    lit = relief.render(camera, settings).image.astype(int)
    pos = _positions(relief)
    terrain = pos[..., 3] > 0
    assert (np.abs(lit - dark).sum(-1)[terrain] > 30).mean() > 0.02  # unshadowed, the flank is lit
    img = relief.render(camera, settings.replace(**SHADOWS[method])).image.astype(int)
    wrong = (np.abs(img - dark).sum(-1) > 6) & terrain
    assert wrong.mean() < 0.001, (method, wrong.mean())

