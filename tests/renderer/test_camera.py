"""Camera: presets, free camera, matrices, camera-relative precision, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shaderkit.errors import UsageError
from shaderkit.renderer.scene.camera import Camera, perspective
from shaderkit.renderer.scene.presets import PRESETS, preset_camera, preset_names
from shaderkit.renderer.scene.ubo_blocks import CAMERA_CONFIG
from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world, world_to_lat_lon_alt

ORIGINAL_PRESETS = {"grossglockner", "grossglockner_shadow", "grossglockner_topdown", "hochgrubach_spitze",
                    "karwendel", "schneeberg", "stephansdom", "stephansdom_closeup", "weichtalhaus", "wien"}


def project(camera: Camera, world) -> np.ndarray:
    rel = camera.relative64(world)
    clip = camera.view_projection() @ np.append(rel, 1.0)
    return clip[:3] / clip[3]


def test_all_original_presets_exist_with_the_original_defaults():
    assert ORIGINAL_PRESETS <= set(preset_names())
    for name in preset_names():
        cam = preset_camera(name)
        assert (cam.fov_deg, cam.near, cam.far, cam.viewport) == (60.0, 1.0, 1e6, (1920, 1080))
        # the look-at point projects to the centre of the screen, in front of the camera
        ndc = project(cam, cam.target)
        assert ndc[:2] == pytest.approx((0.0, 0.0), abs=1e-9) and -1.0 < ndc[2] < 1.0


def test_grossglockner_preset_in_world_units():
    cam = preset_camera("grossglockner")
    centre = lat_lon_alt_to_world(47.07386676653372, 12.694470292406267, 3798.0)
    assert centre[2] == pytest.approx(3798.0 / math.cos(math.radians(47.07386676653372)))
    np.testing.assert_allclose(cam.position - centre, (-300, -400, 100), atol=1e-6)
    np.testing.assert_allclose(cam.target - centre, (0, 0, -100), atol=1e-6)
    lat, lon, alt = cam.lat_lon_alt()
    assert alt == pytest.approx((centre[2] + 100) * math.cos(math.radians(lat)))


def test_weichtalhaus_is_two_points():
    cam = preset_camera("weichtalhaus")
    np.testing.assert_allclose(world_to_lat_lon_alt(cam.position), (47.74562, 15.75643, 1400.0), atol=1e-9)
    np.testing.assert_allclose(world_to_lat_lon_alt(cam.target), (47.74977, 15.77830, 1000.0), atol=1e-9)


def test_topdown_falls_back_to_north_up():
    cam = preset_camera("grossglockner_topdown")
    np.testing.assert_allclose(cam.forward, (0, 0, -1), atol=1e-12)
    np.testing.assert_allclose(cam.axes[1], (0, 1, 0), atol=1e-12)  # screen up = north
    np.testing.assert_allclose(cam.axes[0], (1, 0, 0), atol=1e-12)  # screen right = east


def test_unknown_preset_lists_the_valid_names():
    with pytest.raises(UsageError) as info:
        preset_camera("matterhorn")
    for name in ("grossglockner", "karwendel", "jacksboro", "wien"):
        assert name in str(info.value)


@pytest.mark.parametrize("viewport", [(0, 1080), (1920, 0), (100000, 1080), (1920, 100000), (-5, 5),
                                      (12.5, 10), "big", (1, 2, 3)])
def test_bad_viewports(viewport):
    with pytest.raises(UsageError, match="viewport"):
        preset_camera("grossglockner", viewport)


def test_bad_camera_arguments():
    with pytest.raises(UsageError, match="coincide"):
        Camera((0, 0, 0), (0, 0, 0))
    with pytest.raises(UsageError, match="near"):
        Camera((0, 0, 0), (1, 0, 0), near=0)
    with pytest.raises(UsageError, match="fov"):
        Camera((0, 0, 0), (1, 0, 0), fov_deg=180)
    with pytest.raises(UsageError, match="finite"):
        Camera((0, 0, np.nan), (1, 0, 0))


def test_free_camera_in_lat_lon_alt():
    eye, target = (47.0, 11.0, 3000.0), (47.05, 11.1, 2000.0)
    cam = Camera.from_lat_lon_alt(eye, target, viewport=(800, 600))
    np.testing.assert_allclose(cam.lat_lon_alt(), eye, atol=1e-9)
    assert project(cam, lat_lon_alt_to_world(*target))[:2] == pytest.approx((0, 0), abs=1e-9)
    # the URL's look-at: 1000 world units along the view direction
    assert np.linalg.norm(cam.look_at_point() - cam.position) == pytest.approx(1000.0)


def test_matrices():
    cam = preset_camera("karwendel", (1280, 720))
    r = cam.view_rotation()
    np.testing.assert_allclose(r[:3, :3] @ r[:3, :3].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r[:3, :3]) == pytest.approx(1.0)
    # view_rotation on relative positions == full view matrix on world positions
    p = cam.target + np.array([120.0, -40.0, 7.0])
    np.testing.assert_allclose(r @ np.append(p - cam.position, 1), cam.view_matrix() @ np.append(p, 1), atol=1e-6)
    # glm::perspective(60 deg, 16:9, 1, 1e6)
    proj = perspective(60, 16 / 9, 1, 1e6)
    assert proj[1, 1] == pytest.approx(1 / math.tan(math.radians(30)))
    assert proj[0, 0] == pytest.approx(proj[1, 1] * 9 / 16)
    near = proj @ np.array([0, 0, -1.0, 1]); far = proj @ np.array([0, 0, -1e6, 1])
    assert near[2] / near[3] == pytest.approx(-1.0) and far[2] / far[3] == pytest.approx(1.0)
    # the camera UBO packs: 416 bytes, matrices in maths convention
    values = cam.camera_config()
    assert len(CAMERA_CONFIG.pack(values)) == 416
    np.testing.assert_allclose(values["inv_view_proj"] @ values["view_proj"], np.eye(4), atol=1e-9)
    np.testing.assert_allclose(values["inv_view"] @ values["view"], np.eye(4), atol=1e-12)


def test_frustum_planes_and_rays():
    cam = preset_camera("grossglockner")
    planes = cam.frustum_planes()
    inside = cam.relative64(cam.target)
    assert np.all(planes[:, :3] @ inside + planes[:, 3] >= 0)
    behind = -cam.forward * 100
    assert (planes[:, :3] @ behind + planes[:, 3] < 0).any()
    np.testing.assert_allclose(cam.ray_direction(np.array([0.0, 0.0])), cam.forward, atol=1e-9)
    corner = cam.ray_direction(np.array([1.0, 1.0]))
    # the top-right ray lies on the right and top planes
    assert planes[1, :3] @ corner == pytest.approx(0, abs=1e-9)
    assert planes[3, :3] @ corner == pytest.approx(0, abs=1e-9)
    np.testing.assert_allclose(cam.pixel_to_ndc(960, 540), (0, 0))
    np.testing.assert_allclose(cam.pixel_to_ndc(0, 0), (-1, 1))


def test_camera_relative_precision_at_5km():
    # Mercator y = 5.9e6 m (47 N): float32 itself resolves only 0.5 m there
    camera_pos = np.array([1413141.9688410051, 5.9e6, 5566.4321])
    rng = np.random.default_rng(11)
    directions = rng.normal(size=(1000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    vertices = camera_pos + directions * 5000.0 + rng.uniform(-1e-3, 1e-3, (1000, 3))
    cam = Camera(camera_pos, camera_pos + np.array([0.0, 1.0, -0.2]))
    exact = vertices - camera_pos  # float64
    ulp_5km = float(np.spacing(np.float32(5000.0)))  # 0.000488 m
    assert ulp_5km == pytest.approx(2 ** -11)
    rel = cam.relative(vertices)
    assert rel.dtype == np.float32
    assert np.max(np.abs(rel.astype(np.float64) - exact)) <= ulp_5km
    assert np.max(np.abs(np.linalg.norm(rel.astype(np.float64), axis=1) - 5000.0)) <= ulp_5km + 2e-3
    # what this avoids: subtracting after casting to float32 is off by up to a quarter metre
    naive = vertices.astype(np.float32) - camera_pos.astype(np.float32)
    assert np.max(np.abs(naive.astype(np.float64) - exact)) > 0.05


def test_jacksboro_preset_sees_the_dem(jacksboro):
    cam = preset_camera("jacksboro")
    assert PRESETS["jacksboro"].note
    lat, lon, alt = cam.lat_lon_alt()
    assert jacksboro.south < lat < jacksboro.north and jacksboro.west < lon < jacksboro.east
    assert alt > np.nanmax(jacksboro.heights) + 500  # above the highest point
    # most of the DEM's cells are in front of the camera and inside the frustum
    rows = np.linspace(jacksboro.north, jacksboro.south, 30)
    cols = np.linspace(jacksboro.west, jacksboro.east, 30)
    lon_g, lat_g = np.meshgrid(cols, rows)
    world = lat_lon_alt_to_world(lat_g.ravel(), lon_g.ravel(), np.full(lat_g.size, 500.0))
    rel = cam.relative64(world)
    planes = cam.frustum_planes()
    inside = np.all(rel @ planes[:, :3].T + planes[:, 3] >= 0, axis=1)
    assert inside.mean() > 0.5
