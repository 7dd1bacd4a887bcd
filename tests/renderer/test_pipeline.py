"""The deferred pipeline on llvmpipe: G-buffer formats, goldens, overlays, normal and curtain
modes, lazily made targets, picking read-back."""

from __future__ import annotations

import numpy as np
import pytest

from shaderkit.renderer.contact_sheet import contact_sheet
from shaderkit.renderer.scene.settings import OVERLAY_NAMES, RenderSettings

from .pipeline_support import *  # the embedded pipeline's fixtures (pytest looks for them here)
from .pipeline_support import PROJECT, SMALL, check_golden, default_camera

pytestmark = pytest.mark.usefixtures("gl_ok")

OVERLAY_SIZE = (128, 72)
UBER_DIR = PROJECT / "benchmarks" / "uber"  # shader files only: tests import nothing from there


def test_gbuffer_attachments_have_the_original_formats(embedded_pipeline):
    embedded_pipeline.render(default_camera(), RenderSettings())
    g = embedded_pipeline.targets.gbuffer
    formats = g.formats()
    assert {k: f.internal_format for k, f in formats.items()} == {
        "albedo": "RGB8", "position": "RGBA32F", "normal": "RG16UI", "distance": "R32UI",
        "depth": "DEPTH_COMPONENT32F"}
    assert (formats["depth"].depth_bits, formats["depth"].depth_type) == (32, "FLOAT")
    assert (formats["position"].red_bits, formats["position"].red_type) == (32, "FLOAT")
    assert (formats["distance"].red_bits, formats["distance"].red_type) == (32, "UNSIGNED_INT")
    assert [g.textures[n].dtype for n in ("albedo", "position", "normal", "distance")] == \
        ["f1", "f4", "u2", "u4"]


def test_gbuffer_clear_values_mark_the_sky(embedded_pipeline):
    frame = embedded_pipeline.render(default_camera(), RenderSettings())
    g = embedded_pipeline.targets.gbuffer
    position = g.read_all("position")
    distance = g.read_all("distance")[..., 0]
    sky = position[..., 3] < 0
    assert 0.1 < sky.mean() < 0.9, "the default view shows sky and terrain"
    assert np.all(position[sky][:, 3] == -1.0)
    assert np.all(distance[sky] == 0), "R32UI is cleared exactly (0 = sky), not with float bits"
    assert np.all(distance[~sky] > 0)
    assert frame.image.shape == (SMALL[1], SMALL[0], 3)


def test_default_scene_golden(embedded_pipeline):
    frame = embedded_pipeline.render(default_camera(), RenderSettings())
    assert frame.stats.tiles > 0 and frame.albedo_kinds == {"hypsometric"}
    check_golden("default", frame.image)


@pytest.mark.parametrize("preset_name", ["grossglockner", "karwendel"])
def test_austria_presets_golden(gl_context, shared_cache, austria_source, preset_name):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.presets import preset_camera

    pipeline = Pipeline(gl_context, austria_source, cache=shared_cache)
    try:
        frame = pipeline.render(preset_camera(preset_name, SMALL), RenderSettings())
    finally:
        pipeline.release()
    assert frame.stats.tiles > 0
    check_golden(f"austria_{preset_name}", frame.image)


def test_every_overlay_golden_contact_sheet(embedded_pipeline):
    camera = default_camera(OVERLAY_SIZE)
    base = RenderSettings(shadow_map_size=512)
    images, labels = [], []
    for mode, name in OVERLAY_NAMES.items():
        frame = embedded_pipeline.render(camera, base.for_overlay(mode))
        images.append(frame.image)
        labels.append(f"{mode} {name}")
    assert len({im.tobytes() for im in images}) == len(images), "every overlay changes the image"
    check_golden("overlays", contact_sheet(images, labels, columns=5))


def test_normal_modes_agree_on_smooth_terrain(embedded_pipeline):
    from shaderkit.renderer.reference.encoding import angle_deg, octahedral_decode

    camera = default_camera()
    normals = {}
    for mode in (0, 1):
        frame = embedded_pipeline.render(camera, RenderSettings(normal_mode=mode))
        g = embedded_pipeline.targets.gbuffer
        terrain = g.read_all("position")[..., 3] > 0
        normals[mode] = octahedral_decode(g.read_all("normal"))[terrain]
        if mode == 0:
            check_golden("normal_mode_fragment", frame.image)
    angles = angle_deg(normals[0], normals[1])
    assert np.median(angles) < 10.0, "per-fragment and per-vertex normals describe one surface"
    assert np.all(normals[1][:, 2] > 0), "terrain normals point up"


def test_curtains_hang_below_the_tile_borders(embedded_pipeline):
    camera = default_camera()
    hits = {}
    for mode in (1, 3):
        embedded_pipeline.render(camera, RenderSettings(curtain_mode=mode))
        hits[mode] = int((embedded_pipeline.targets.gbuffer.read_all("distance") > 0).sum())
    assert 0 < hits[3] < hits[1], "mode 3 draws the curtains alone: some, far fewer than the surface"
    embedded_pipeline.render(camera, RenderSettings(curtain_mode=2))
    albedo = embedded_pipeline.targets.gbuffer.read_all("albedo")
    red = np.all(albedo == (255, 0, 0), axis=-1)
    assert red.sum() <= hits[3], "mode 2 paints only curtain fragments red"


def test_ssao_and_shadow_targets_and_programs_only_when_enabled(gl_context, embedded_source):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    pipeline = Pipeline(gl_context, embedded_source)
    try:
        pipeline.render(default_camera(), RenderSettings())
        assert pipeline.targets.ssao is None and pipeline.targets.shadows is None
        assert {k.program for k in pipeline.cache.handles} == {"atmosphere_bg", "tile", "compose"}
        pipeline.render(default_camera(), RenderSettings(ssao=True, csm=True, shadow_map_size=256))
        assert pipeline.targets.ssao is not None and pipeline.targets.shadows.size == 256
        shadow_format = pipeline.gl.texture_format(pipeline.targets.shadows.textures[0])
        assert (shadow_format.internal_format, shadow_format.depth_bits) == ("DEPTH_COMPONENT32F", 32)
        assert {k.program for k in pipeline.cache.handles} >= {"ssao", "ssao_blur", "shadowmap"}
    finally:
        pipeline.release()


class FlatSource:
    """Every tile flat at one height: distances the CPU knows exactly."""

    name = "flat"
    max_zoom = 14
    coverage = None

    def __init__(self, height_m: float):
        from shaderkit.renderer.terrain.heights import encode_heights

        self.height_m = height_m
        self.rgb = encode_heights(np.full((65, 65), height_m))

    def fetch(self, tile):
        from shaderkit.renderer.terrain.tiledata import TileData

        return TileData(tile, self.rgb)

    def height_range(self, tile):
        return (self.height_m, self.height_m)

    def close(self):
        pass


def _cpu_distance(camera, x, y, height_m):
    """Ray of pixel (x, y) against the surface z = h / cos(lat(y)) (fixed-point iteration)."""
    from shaderkit.renderer.terrain.geo import height_scale, latitude_of_y

    d = camera.ray_direction(camera.pixel_to_ndc(x + 0.5, y + 0.5))
    t = 0.0
    for _ in range(6):
        p = camera.position + d * t
        t = (height_m * float(height_scale(latitude_of_y(p[1]))) - camera.position[2]) / d[2]
    return t


def test_picking_reads_back_the_log_distance(gl_context):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.scene.picking import ORIGINAL_LOG
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    camera = Camera(lat_lon_alt_to_world(47.0, 12.0, 1500.0), lat_lon_alt_to_world(46.97, 12.0, 500.0), SMALL)
    pipeline = Pipeline(gl_context, FlatSource(500.0))
    step = 13.0 * 2.0 ** -24  # relative step of the float32-computed code (scene.picking)
    try:
        pipeline.render(camera, RenderSettings())
        g = pipeline.targets.gbuffer
        for x, y in [(80, 60), (10, 80), (150, 70), (80, 89), (40, 50)]:
            code = g.read_distance_code(x, y)
            stored = float(g.read_position(x, y)[3])
            decoded = float(ORIGINAL_LOG.decode(code))
            assert abs(decoded - stored) <= step * stored, "the code round-trips within its step"
            assert abs(int(ORIGINAL_LOG.encode(stored)) - code) <= 512, "the GPU encodes like the CPU"
            known = _cpu_distance(camera, x, y, 500.0)
            assert abs(decoded - known) / known < 1e-5, (x, y, decoded, known)
            picked = pipeline.pick(x, y)
            assert picked.hit and abs(picked.alt - 500.0) < 0.05
        sky_y = 0  # the top row looks above the horizon
        assert g.read_distance_code(80, sky_y) == 0 and pipeline.pick(80, sky_y).status == "sky"
    finally:
        pipeline.release()


def test_picking_with_the_unlimited_encoding_beyond_the_originals_range(gl_context):
    """The float32-bits variant reads back distances past e^13 = 442413 units, where the
    original's log32 code saturates (its picks there can only say 'beyond range')."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    # a camera 20 km up, looking at the horizon: the far ground is well beyond 442 km
    camera = Camera(lat_lon_alt_to_world(47.0, 12.0, 20000.0), lat_lon_alt_to_world(43.5, 12.0, 500.0), SMALL)
    pipeline = Pipeline(gl_context, FlatSource(500.0))
    try:
        results = {}
        for encoding in (0, 1):
            pipeline.render(camera, RenderSettings(distance_encoding=encoding))
            g = pipeline.targets.gbuffer
            far = [(x, y) for y in range(SMALL[1]) for x in (20, 80, 140)
                   if float(g.read_position(x, y)[3]) > 442413.0]
            assert far, "the view must reach past the original encoding's range"
            x, y = far[0]
            results[encoding] = (pipeline.pick(x, y), float(g.read_position(x, y)[3]))
        original, stored = results[0]
        assert original.status == "beyond_range"
        unlimited, stored1 = results[1]
        assert unlimited.hit and abs(unlimited.distance - stored1) <= 1e-7 * stored1
        assert abs(unlimited.alt - 500.0) < 5.0
    finally:
        pipeline.release()


@pytest.mark.parametrize("settings", [RenderSettings(), RenderSettings(overlay=2), RenderSettings(overlay=101),
                                      RenderSettings(normal_mode=0)], ids=["none", "tiles", "steepness", "frag-normals"])
def test_benchmark_uber_shaders_match_the_variants(embedded_pipeline, settings):
    """The renderer benchmark's baseline (run-time branches on shared_config) must draw the same
    image as the meta-compiled variant, or its timings compare different work."""
    from shaderkit.renderer.reference.uber import uber_handles

    camera = default_camera((96, 54))
    variant = embedded_pipeline.render(camera, settings).image
    embedded_pipeline.overrides = uber_handles(embedded_pipeline.cache, UBER_DIR, PROJECT / "shaders")
    try:
        uber = embedded_pipeline.render(camera, settings).image
    finally:
        embedded_pipeline.overrides = {}
    assert np.abs(variant.astype(int) - uber.astype(int)).max() <= 1


class SparseFlatSource(FlatSource):
    """A tile folder that stops at zoom 9: deeper tiles are missing (empty), not absent terrain."""

    def fetch(self, tile):
        from shaderkit.renderer.terrain.tiledata import TileData

        return TileData(tile, self.rgb if tile.z <= 9 else None)


def test_missing_zooms_fall_back_to_the_nearest_stored_ancestor(gl_context):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    camera = Camera(lat_lon_alt_to_world(47.0, 12.0, 1500.0), lat_lon_alt_to_world(46.97, 12.0, 500.0), SMALL)
    hits = {}
    for source in (FlatSource(500.0), SparseFlatSource(500.0)):
        pipeline = Pipeline(gl_context, source)
        try:
            frame = pipeline.render(camera, RenderSettings())
            hits[type(source).__name__] = int((pipeline.targets.gbuffer.read_all("distance") > 0).sum())
        finally:
            pipeline.release()
        if isinstance(source, SparseFlatSource):
            assert frame.tiles and max(t.z for t in frame.tiles) <= 9
    assert hits["SparseFlatSource"] == hits["FlatSource"], "no holes where finer tiles are missing"
