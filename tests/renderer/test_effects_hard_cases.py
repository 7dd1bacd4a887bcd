"""AO and shadow methods on analytic scenes and their hard cases, and reverse-Z depth precision.

Scenes are DEM rasters made from functions (terrain.dem.dem_from_arrays -> DemTileSource), so the
whole pipeline runs on them; expectations come from the exact CPU ground truth on the same DEM
(renderer/groundtruth.py, itself checked against closed forms in test_groundtruth.py) or from a
closed form (a flat plane: AO 1, never shadowed; sun below the horizon: all shadowed; a long canyon's
centre line: AO 1 / sqrt(1 + (2H/W)^2)).  Tolerances, each with its reason, are in TOLERANCES.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

from .pipeline_support import SHADOW_METHODS, analytic_dem, gl_ok, shared_cache  # noqa: F401

LAT0, LON0 = 47.0, 11.0
SIZE = (192, 108)
SSAO_VARIANTS = {
    "kernel64": {"ssao_kernel": 64}, "kernel32": {}, "kernel8": {"ssao_kernel": 8},
    "falloff": {"ssao_sample_falloff": True}, "half_res": {"ssao_half_res": True, "ssao_blur_fix": True},
    "horizon": {"ssao_method": "horizon", "ssao_blur_fix": True},
    "horizon_half": {"ssao_method": "horizon", "ssao_half_res": True, "ssao_blur_fix": True},
    "compact_horizon": {"ssao_method": "horizon", "compact_gbuffer": True},
    "horizon_refined": {"ssao_method": "horizon", "ssao_blur_fix": True, "ssao_horizon_refine": True},
    "horizon_half_refined": {"ssao_method": "horizon", "ssao_half_res": True, "ssao_blur_fix": True,
                             "ssao_horizon_refine": True},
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


SHADOWS = SHADOW_METHODS
TOLERANCES = {
    "flat_ao_min": 0.99,            # the issue's bound; R8 rounding is 1/255
    "canyon_floor": 0.02,           # the issue's bound, horizon slices only (the kernel's (1-occ/N)^3 is another quantity)
    # the ground truth (of the drawn surface) vs the closed form on a canyon's centre line: the ball cuts
    # the rims of the azimuths near the axis (+0.0036 at R = 214 m, 45 deg canyon) and the zoom-18 mesh
    # (1.6 m vertices) moves a sharp rim outwards by up to a vertex (+0.009, steep canyon)
    "canyon_truth_vs_closed_form": 0.012,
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


# name -> (centre y, depth H, floor half-width, rim half-width W/2) in metres; long east-west canyons
# (the DEM's 1.5 km), 800 m apart, so neither is in the other's frame or SSAO ball
CANYONS = {"45deg": (-400.0, 70.0, 30.0, 100.0), "steep": (400.0, 50.0, 45.0, 50.0)}
CANYON_ALTITUDE, CANYON_FOV = 2000.0, 10.0  # straight down: R = 214 m, 3.2 m pixels, the frame 618 x 338 m


def _canyons(x, y):
    """1000 m plateau; each canyon's floor |y - c| < a sits H lower, its walls rise linearly to the rim."""
    h = np.full(np.broadcast(x, y).shape, 1000.0)
    for c, depth, a, rim in CANYONS.values():
        h -= depth * (1.0 - np.clip((np.abs(y - c) - a) / (rim - a), 0.0, 1.0))
    return h


@pytest.fixture(scope="module")
def canyons_dem():
    return _dem(_canyons, 0.01, 0.01, 0.00002, "two canyons")  # 1.5 x 2.2 m cells


@pytest.fixture(scope="module")
def canyons(gl_context, shared_cache, canyons_dem):  # noqa: F811
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    p = Pipeline(gl_context, DemTileSource(canyons_dem), cache=shared_cache)
    yield p
    p.release()


@pytest.fixture(scope="module")
def flat(gl_context, shared_cache, flat_dem):  # noqa: F811
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    p = Pipeline(gl_context, DemTileSource(flat_dem), cache=shared_cache)
    yield p
    p.release()


@pytest.fixture(scope="module")
def relief(gl_context, shared_cache, relief_dem):  # noqa: F811
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.terrain.demtiles import DemTileSource

    p = Pipeline(gl_context, DemTileSource(relief_dem), cache=shared_cache)
    yield p
    p.release()


def _world(x, y, alt):
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS, lat_lon_alt_to_world

    lat = LAT0 + math.degrees(y / EARTH_RADIUS)
    lon = LON0 + math.degrees(x / (EARTH_RADIUS * math.cos(math.radians(LAT0))))
    return lat_lon_alt_to_world(lat, lon, alt)


def _near_and_far_camera(size=SIZE):
    """0.7 m above the plane, pitched 15 deg down: the bottom row meets it ~1 m away; the top
    terrain row is ~180-250 world units away (the next one up is sky, 0.25 deg above the horizontal)."""
    from shaderkit.renderer.scene.camera import Camera

    eye = _world(0.0, -100000.0, 500.7)
    target = _world(0.0, -100000.0 + 1000.0, 500.7 - 1000.0 * math.tan(math.radians(15.0)))
    return Camera(eye, target, size, 60.0, near=0.1)


def _grazing_camera(aim_north_m: float, size=SIZE, row: int = 20):
    """0.7 m above the plane, 90 deg field of view, ``row``'s centre ray through the plane point
    ``aim_north_m`` north of the eye: the bottom row meets the plane ~1.04 world units away, ``row``
    (a few 1e-5 rad below the horizon) tens of km away and ~1.7 times as far at the frame's sides."""
    from shaderkit.renderer.scene.camera import Camera

    fov = 90.0
    eye = _world(0.0, -100000.0, 500.7)
    aim = _world(0.0, -100000.0 + aim_north_m, 500.0) - eye
    above_axis = math.atan((1.0 - (row + 0.5) / (size[1] / 2)) * math.tan(math.radians(fov / 2)))
    pitch = math.asin(aim[2] / np.linalg.norm(aim)) - above_axis
    return Camera(eye, eye + 1000.0 * np.array([0.0, math.cos(pitch), math.sin(pitch)]), size, fov, near=0.1)


def _spans_1_m_to_49_km(dist) -> bool:
    # world units (the SSAO radius's and fade's; 1.44 per metre here)
    return bool(((dist > 0) & (dist < 1.5)).sum() > 100 and ((dist > 45000.0) & (dist < 49000.0)).sum() > 10)


@pytest.fixture(scope="module")
def near_and_far_camera(flat):
    """A frame of the plane with pixels nearer than 1.5 and between 45 and 49 km.  Searched, not
    computed: the grazing row's distance is h / angle with h ~ 1, and the plane as drawn (llvmpipe)
    sits 0.001-0.2 m below 500 m at 10-40 km, by tile, which moves that row by up to ~20 %."""
    for aim in (21000.0, 20000.0, 22000.0, 19000.0, 23000.0, 18000.0, 24000.0):
        camera = _grazing_camera(aim)
        flat.render(camera, _settings())
        if _spans_1_m_to_49_km(_positions(flat)[..., 3]):
            return camera
    pytest.fail("no aim from 18 to 24 km north gives pixels both nearer than 1.5 and at 45-49 km")


def _far_camera(size=SIZE):
    """3 km above the plane, 10 deg field of view pitched 3.5 deg down: 20 km to the horizon,
    the 50-65 km band ~9 rows deep."""
    from shaderkit.renderer.scene.camera import Camera

    eye = _world(0.0, -100000.0, 3500.0)
    target = _world(0.0, -99000.0, 3500.0 - 1000.0 * math.tan(math.radians(3.5)))
    return Camera(eye, target, size, 10.0)


def _relief_camera(size=SIZE):
    from shaderkit.renderer.scene.camera import Camera

    return Camera(_world(1500.0, -1200.0, 2200.0), _world(0.0, 700.0, 1000.0), size, 60.0)


def _settings(elevation=30.0, azimuth=180.0, **kw):
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.scene.sun import light_direction

    light = tuple(float(v) for v in light_direction(azimuth, 90.0 - elevation)) + (0.0,)
    return RenderSettings(sun_light_dir=light, **kw)


# how far (full-resolution pixels) AO spreads from a texel: the level-1 blur's taps at +-1.087 texels
# reach 2 texels per direction; at half resolution 2 half-size texels plus the upsampler's 2 x 2
BLUR_REACH_PX = {"full": 2, "half": 6}


def _dilate(mask: np.ndarray, reach: int) -> np.ndarray:
    """``mask`` grown by ``reach`` pixels (a square: the separable blur's footprint)."""
    h, w = mask.shape
    padded = np.pad(mask, reach)
    out = np.zeros_like(mask)
    for dy in range(2 * reach + 1):
        for dx in range(2 * reach + 1):
            out |= padded[dy:dy + h, dx:dx + w]
    return out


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
    from shaderkit.renderer.gpu.compact_gbuffer import reverse_z_projection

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
def test_flat_plane_ao_from_1_m_to_50_km_and_at_the_screen_borders(gl_ok, flat, near_and_far_camera, name, fix):
    kw = _guarded(name) if fix == "guarded" else SSAO_VARIANTS[name]
    camera = near_and_far_camera
    flat.render(camera, _settings(ssao=True, **kw))
    pos = _positions(flat) if not kw.get("compact_gbuffer") else None
    if pos is None:
        flat.render(camera, _settings())
        pos = _positions(flat)
        flat.render(camera, _settings(ssao=True, **kw))
    ao = _ao(flat)
    dist = pos[..., 3]
    assert _spans_1_m_to_49_km(dist)  # this very frame, as the name says
    # the blur is not depth-aware: it mixes the fade band's AO (50+ km, 0.5 beyond 65 km) into the
    # pixels within its reach, e.g. 150 m away one row below the grazing row; those are left out
    reach = BLUR_REACH_PX["half" if kw.get("ssao_half_res") else "full"]
    inner = (dist > 0) & (dist < 49000.0) & ~_dilate(dist >= 50000.0, reach)
    assert (inner & (dist > 45000.0)).sum() > 0 and (inner & (dist < 1.5)).sum() > 100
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


_STEEP_CANYON = (
    "horizon slices march 8 steps (SSAO_KERNEL_SIZE 32 / 4 directions) of R/8 = 27 m; behind a sharp rim the "
    "tangent z/t peaks at the rim (a kink) and only a step past it is found, so the horizon comes out low: "
    "floor AO +0.01 to +0.09 over the ground truth (mean +0.044 to +0.049; centre line 0.74-0.77, truth 0.716, "
    "closed form 0.707).  A numpy replica of the shader (a diagnosis script, not kept; within 1/255 of the "
    "unblurred render): mean +0.050 at 8 steps (+0.059 with 16 directions), +0.021 at 16, -0.002 at 64, and "
    "64 steps x 16 directions +0.007 (3.2 m pixels): the step count, not directions, blur or resolution")


class CanyonView(NamedTuple):
    camera: object
    local: np.ndarray      # (H, W, 3) metres from the canyon's centre line, x east along it
    radius_m: np.ndarray   # the SSAO radius per pixel in metres
    pixel_m: float         # one pixel on the floor
    truth: np.ndarray      # ground-truth AO, NaN off the floor
    closed_form: float


@pytest.fixture(scope="module")
def canyon_view(canyons):
    """Per canyon (computed once): the straight-down view, its positions and the floor's ground truth
    on the drawn tiles (all at one zoom, so the truth's surface is the one drawn)."""
    from shaderkit.renderer.reference import groundtruth as gt
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS

    views = {}

    def view(name: str) -> CanyonView:
        if name not in views:
            centre, depth, floor_half, rim = CANYONS[name]
            floor_alt = 1000.0 - depth
            camera = Camera(_world(0.0, centre, floor_alt + CANYON_ALTITUDE), _world(0.0, centre, floor_alt), SIZE,
                            CANYON_FOV)
            frame = canyons.render(camera, _settings(quality=4.0))  # quality 4: zoom 18 (1.6 m vertices)
            zooms = {t.z for t in frame.tiles}
            assert len(zooms) == 1, zooms
            pos = _positions(canyons)
            world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
            hf = gt.Heightfield.from_tiles(canyons.source, LAT0 + math.degrees(centre / EARTH_RADIUS), LON0,
                                           600.0, zooms.pop())
            local = hf.frame.world_to_local(world)
            mask = (pos[..., 3] > 0) & (np.abs(local[..., 1]) < floor_half)
            radius = gt.ssao_radius(pos[..., 3])
            truth = gt.per_pixel(hf, world, None, mask, radius=radius, directions=16).ao
            views[name] = CanyonView(camera, local, radius * hf.frame.scale,
                                     2.0 * CANYON_ALTITUDE * math.tan(math.radians(CANYON_FOV / 2.0)) / SIZE[1],
                                     truth, 1.0 / math.sqrt(1.0 + (depth / rim) ** 2))  # 2H/W = H/rim
        return views[name]
    return view


_STEEP_CANYON_REFINED = (
    "SSAO_HORIZON_REFINE finds the rims (floor mean +0.010 full / +0.007 half resolution, was +0.049 / +0.044; "
    "centre line 0.723 / 0.721, truth 0.716): what is left is the scatter of 4 noise-rotated directions, which "
    "the blur does not average out next to sharp walls (per pixel -0.019 .. +0.033 full, -0.021 .. +0.027 half); "
    "a third refinement level (tried by hand, not kept: step / 16) moves the mean to +0.007 / +0.004 and leaves "
    "the scatter")


def _canyon_params():
    for name in ("horizon", "horizon_half", "horizon_refined", "horizon_half_refined"):
        yield pytest.param(name, "45deg", id=f"45deg-{name}")
        reason = _STEEP_CANYON_REFINED if SSAO_VARIANTS[name].get("ssao_horizon_refine") else _STEEP_CANYON
        yield pytest.param(name, "steep", marks=pytest.mark.xfail(reason=reason, strict=True), id=f"steep-{name}")


@pytest.mark.slow
@pytest.mark.parametrize("name, canyon", list(_canyon_params()))
def test_horizon_ao_on_a_canyon_floor_matches_truth_and_closed_form(gl_ok, canyons, canyon_view, name, canyon):
    """Horizon-slice AO on the floor of a long canyon seen straight down (depth H, rims W apart)
    against the ground truth per pixel and, on the centre line, 1 / sqrt(1 + (2H/W)^2).

    Only the horizon slices estimate this quantity; the kernel's (1 - occluded/N)^3 is another one.
    Straight down, the G-buffer point at a step's projection is the terrain column at that step (a
    slanted view returns the surface nearer the camera along the view ray, off the slice).  The
    method sees only the frame: a step leaving it is clamped onto a border texel (a nearer point in
    another azimuth: AO down to -0.06 within R of the left and right edges), so pixels whose ball
    leaves the frame along the canyon are left out; across it both rims are in view.  45 deg walls
    keep the tangent to the rim nearly flat along the wall, so 8 steps of R/8 come close (numpy
    replica of the shader, not kept, 16 directions: +0.007 at 8 steps, 0.000 +- 0.001 at 64);
    sharp rims are beyond 8 steps (``steep``, a strict xfail).  4 directions alone scatter by -0.015 to +0.028 per
    pixel; the blur brings that to -0.004 to +0.012."""
    kw = _guarded(name)
    view = canyon_view(canyon)
    canyons.render(view.camera, _settings(ssao=True, quality=4.0, **kw))
    ao = _ao(canyons)
    x, y = view.local[..., 0], np.abs(view.local[..., 1])
    floor_half = CANYONS[canyon][2]
    # the blur mixes the walls' AO into the floor rows within its reach of their feet
    reach = BLUR_REACH_PX["half" if kw.get("ssao_half_res") else "full"]
    in_frame = np.abs(x) + view.radius_m < np.abs(x[np.isfinite(view.truth)]).max()
    floor = np.isfinite(view.truth) & (y < floor_half - (reach + 0.5) * view.pixel_m) & in_frame
    centre = floor & (y < view.pixel_m)
    assert floor.sum() > 200 and centre.sum() > 50
    # the setup makes the closed form apply (walls, apart from the cut rims far along the axis, in the ball)
    assert np.abs(view.truth[centre] - view.closed_form).max() <= TOLERANCES["canyon_truth_vs_closed_form"]
    err = ao - view.truth
    assert np.abs(err[floor]).max() <= TOLERANCES["canyon_floor"], (name, err[floor].min(), err[floor].max())
    off = np.abs(ao[centre] - view.closed_form)
    assert off.max() <= TOLERANCES["canyon_floor"], (name, view.closed_form, ao[centre].min(), ao[centre].max())


def _relief_truth(relief_dem, camera, pos, mask, **kw):
    from shaderkit.renderer.reference import groundtruth as gt

    hf = gt.Heightfield.from_dem(relief_dem, LAT0, LON0, 4500.0, cell_m=5.0)
    world = pos[..., :3] + np.asarray(camera.position, dtype=np.float64)
    return gt.per_pixel(hf, world, None, mask, **kw), hf


@pytest.mark.parametrize("method", sorted(SHADOWS))
@pytest.mark.parametrize("elevation", [90.0])  # 1-5 deg: test_effects_shadows.py reads the term per pixel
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

