"""The DEM's edge in the default view (issue 15, item 3b): no streaks over no data, and beyond the
data a lit ground seen through the atmosphere instead of dark sky below the horizon.

The embedded DEM (Jacksboro, 236-1076 m, 403 x 344 cells of 3") ends in the default view's top
right and along its far edge.  Tiles reaching past the raster carry heights clamped at the edge
(``TileData.valid`` False there); the original drew them as a flat grey streaky band.  Now the
height texture carries the mask (RG16UI, G = 1 over no data: passes_geometry.with_nodata_channel)
and tile_geometry.glsl cuts the surface there (gl_ClipDistance on desktop GL, a discard in the
GLSL ES texts); atmosphere_bg.frag ends downward rays on a lit ground of a neutral albedo
instead of black.

Measured on llvmpipe, the default camera and sun at 320 x 180 (1280 x 720 in brackets):
  streaks:  terrain pixels beyond the DEM's bounds by more than EDGE_SLACK_M, the farthest of any:
            with the old shaders 850 (13489) pixels, up to 4865 m outside; now 0 (0), the farthest
            80 m (21 m).  The slack is what the cut may overshoot by construction: half a vertex
            spacing (z 12 here: 61 m) plus one DEM cell (75 m: the mask's coverage >= 0.5 reaches
            half a cell beyond the raster, the bilinear footprint another half).
  ground:   the sky-buffer pixels below the horizon (rays reaching z = 0) in the 12 rows above the
            far terrain, against the terrain pixels in the 12 rows below that edge, per column:
            mean luminance old 52.7 (dark sky) against 139.2 (ratio 0.38 (0.30)), darkest band
            row 0.23 (0.22) x the terrain's mean; now 128.7 against 139.6 (ratio 0.92 (0.88)),
            darkest row 0.87 (0.85).  The terrain's own spread there: sd 11 (8 %).  Bounds: the
            ratio within 0.75 .. 1.25 and no band row below 0.6 x the terrain, far from the old
            values, with room for other Mesa versions (the goldens allow 6/255 per channel).
            (With the ground at the cut's height, below: 126.7 against 139.6, ratio 0.91 (0.87),
            darkest row 0.86 (0.84).)

The ground's height (item 3, the cut): the plane sat at z = 0 while a DEM may end at 500-3000 m,
so the rays just past the cut ran on to a plane cam_z / (cam_z - cut_z) times farther than the
cut's last pixels (1.6-2.3x in the views below), through more haze.  Now it sits at the median
height of the cut's last valid samples below the camera (passes_geometry.ground_height,
atmosphere_bg.frag's ground_height).  Measured at 320 x 180 with ``cut_step`` (the median over
columns of the step between the 3 terrain rows below the far edge and the 3 background rows
above it, below the horizon), z = 0 -> now:
  a plateau at 2000 m painted in the ground's own albedo, camera 1500 m above, across its edge
  (only the haze can differ): |dL| 6.5 -> 0.4, mean |dRGB| 10.1 -> 1.0 (at 600 m: 2.4 -> 0.6).
  Austria, the Dolomites edge (the cut's median 1540 m) from 46.3 N 11.5 E, 3500 m: |dL|
  23.7 -> 14.0, |dRGB| 23.3 -> 15.6.
  The lowland edges of the embedded DEM (500-650 m) get 1.5-2 levels more step (default view
  14.6 -> 16.3; from 36.70 N 84.25 W, 1500 m, north over its north edge 27.4 -> 29.6): there the
  step is the neutral ground albedo against the brighter lowland tint under a low sun, which the
  extra haze of the farther z = 0 plane had partly hidden.  No skirt: the ground is a background
  without depth, so a cut seen from above shows no gap, and a wall down to it would add a lit cliff.
"""

from __future__ import annotations

import math

import numpy as np

from .pipeline_support import (  # noqa: F401
    MasksDropped,
    SourceWrapper,
    default_camera,
    embedded_pipeline,
    embedded_source,
    gl_ok,
    shared_cache,
)

SIZE = (320, 180)
EDGE_SLACK_M = 150.0          # half a z-12 vertex spacing (61 m) + one DEM cell (75 m), rounded up
GROUND_RATIO = (0.75, 1.25)   # band mean luminance / terrain mean luminance beside it (old 0.38, now 0.92)
DARKEST_ROW_RATIO = 0.6       # the darkest band row / the terrain's mean (old 0.23, now 0.87)
NEAR_ROWS = 12                # how far above / below the terrain's far edge the two samples reach
STEP_ROWS = 3                 # cut_step: rows each side of the terrain's far edge
# the plateau painted in the ground's albedo: only the haze can differ (z = 0: 6.5 / 10.1, now 0.4 / 1.0)
MATCHED_STEP_MAX = (2.0, 3.0)   # |dL|, mean |dRGB| in 1/255 steps
# the Dolomites edge (z = 0: 23.7 / 23.3, now 14.0 / 15.6): half-way, room for Mesa rounding both ways
DOLOMITES_STEP_MAX = (18.0, 19.0)
DOLOMITES_VIEW = "campos=46.3_11.5_3500&lookat=46.0_11.5_1500"  # from 46.3 N 11.5 E, 3500 m, south


def _luminance(rgb: np.ndarray) -> np.ndarray:
    rgb = rgb.astype(np.float64)
    return 0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]


def outside_dem(frame, position, dem) -> dict:
    """Terrain pixels (G-buffer w > 0) whose world point lies beyond the DEM's bounds by more than
    EDGE_SLACK_M, and the farthest (metres on the ground) any terrain pixel lies outside."""
    from shaderkit.renderer.terrain.geo import EARTH_RADIUS, world_to_lat_lon_alt

    terrain = position[..., 3] > 0
    world = position[..., :3].astype(np.float64) + np.asarray(frame.camera.position, dtype=np.float64)
    lat, lon, _ = np.moveaxis(world_to_lat_lon_alt(world[terrain]), -1, 0)
    b = dem.bounds
    m_per_deg = math.radians(1.0) * EARTH_RADIUS
    dx = np.maximum.reduce([b.xmin - lon, lon - b.xmax, np.zeros_like(lon)]) * m_per_deg * np.cos(np.radians(lat))
    dy = np.maximum.reduce([b.ymin - lat, lat - b.ymax, np.zeros_like(lat)]) * m_per_deg
    beyond = np.hypot(dx, dy)
    return {"pixels": int((beyond > EDGE_SLACK_M).sum()), "max_m": float(beyond.max(initial=0.0))}


def ground_band(frame, position) -> dict:
    """The sky-buffer pixels below the horizon (the row's centre ray reaches z = 0 within the
    sky's 2000 km) in the NEAR_ROWS rows above the far terrain, against the terrain pixels in the
    NEAR_ROWS rows below that edge, column by column: mean luminances and the darkest band row."""
    camera = frame.camera
    w, h = camera.viewport
    ndc = camera.pixel_to_ndc(np.full(h, w / 2.0), np.arange(h) + 0.5)
    dz = camera.ray_direction(ndc)[:, 2]
    ground_rows = dz < -(camera.position[2] / 1000.0) / 2000.0   # the sky's ray ends on the ground
    terrain = position[..., 3] > 0
    lum = _luminance(frame.image)
    band, near = np.zeros_like(terrain), np.zeros_like(terrain)
    for x in range(w):
        rows = np.flatnonzero(terrain[:, x])
        if rows.size == 0:
            continue
        top = rows[0]                                           # the far edge of the terrain
        above = np.arange(max(top - NEAR_ROWS, 0), top)
        above = above[ground_rows[above] & ~terrain[above, x]]
        if above.size < NEAR_ROWS // 2:
            continue
        band[above, x] = True
        below = np.arange(top, min(top + NEAR_ROWS, h))
        near[below[terrain[below, x]], x] = True
    row_means = [lum[y][band[y]].mean() for y in range(h) if band[y].sum() >= 8]
    return {"band_pixels": int(band.sum()), "terrain_pixels": int(near.sum()),
            "band": float(lum[band].mean()), "terrain": float(lum[near].mean()),
            "terrain_sd": float(lum[near].std()), "darkest_row": float(min(row_means))}


def render_default(pipeline):
    """The render command's default scene (the preset's camera and its default sun) at SIZE."""
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    _, _, camera, settings = build_scene(RenderSettings(), SceneRequest(size=SIZE), log=lambda _m: None)
    frame = pipeline.render(camera, settings)
    return frame, pipeline.targets.gbuffer.read_all("position")


def test_no_terrain_is_drawn_over_no_data(gl_ok, embedded_pipeline, embedded_source):  # noqa: F811
    frame, position = render_default(embedded_pipeline)
    masked = [t for t in frame.tiles if embedded_source.fetch(t).valid is not None]
    assert masked, "the default view reaches past the DEM (tiles with a valid mask)"
    found = outside_dem(frame, position, embedded_source.dem)
    print(f"terrain beyond the DEM: {found}")
    assert found["pixels"] == 0 and found["max_m"] <= EDGE_SLACK_M, found
    assert (position[..., 3] > 0).mean() > 0.5, "the rest of the terrain is still drawn"


def test_an_r16ui_height_texture_reads_as_all_valid(gl_ok, gl_context, shared_cache, embedded_source):  # noqa: F811
    """Without the G channel (an R16UI texture: the browser viewer's tiles) nothing is discarded,
    and the metric above finds the old streaks (the reversed check of the test above)."""
    from shaderkit.renderer.gpu.pipeline import Pipeline

    pipeline = Pipeline(gl_context, MasksDropped(embedded_source), cache=shared_cache)
    try:
        frame, position = render_default(pipeline)
    finally:
        pipeline.release()
    found = outside_dem(frame, position, embedded_source.dem)
    print(f"terrain beyond the DEM, masks dropped: {found}")
    assert found["pixels"] > 200 and found["max_m"] > 1000.0, found


def test_beyond_the_data_the_ground_is_not_dark_sky(gl_ok, embedded_pipeline):  # noqa: F811
    frame, position = render_default(embedded_pipeline)
    m = ground_band(frame, position)
    print(f"below the horizon beyond the data: {m}")
    assert m["band_pixels"] > 500 and m["terrain_pixels"] > 500, m
    ratio = m["band"] / m["terrain"]
    assert GROUND_RATIO[0] <= ratio <= GROUND_RATIO[1], (ratio, m)
    assert m["darkest_row"] >= DARKEST_ROW_RATIO * m["terrain"], m


def test_the_ground_follows_the_sun(gl_ok, embedded_pipeline):  # noqa: F811
    """The ground is lit by shared_config's sun as the terrain is: a sun at the zenith brightens
    the band against a sun below the horizon (ambient light only)."""
    from shaderkit.renderer.scene.settings import RenderSettings

    camera = default_camera(SIZE)
    bands = {}
    for name, sun in (("zenith", (0.0, 0.0, -1.0, 0.0)), ("below", (0.0, 0.0, 1.0, 0.0))):
        frame = embedded_pipeline.render(camera, RenderSettings(sun_light_dir=sun))
        bands[name] = ground_band(frame, embedded_pipeline.targets.gbuffer.read_all("position"))["band"]
    print(f"band luminance by sun: {bands}")
    assert bands["zenith"] > bands["below"] + 5.0, bands


class _Text:
    """A stage text for ProgramCache.adhoc (it reads ``text`` and ``canonical_hash``)."""

    def __init__(self, text: str):
        import hashlib

        self.text = text
        self.canonical_hash = hashlib.sha256(text.encode()).hexdigest()


def test_the_es_texts_discard_where_desktop_gl_clips(gl_ok, embedded_pipeline):  # noqa: F811
    """GLSL ES 3.00 has no gl_ClipDistance: its tile stages pass the flag on and discard above 0.5
    (the browser viewer's path).  The es300 texts, drawn on desktop GL (only the #version line
    swapped), cut the default view where the gl330 clip plane does: the same terrain pixels but
    for rasterisation at the cut's own edge (measured: 0 of 57600 pixels differ at 320 x 180;
    bound 0.1 %, for other drivers' edge rules)."""
    from shaderkit.preprocess import Preprocessor

    from .pipeline_support import PROJECT

    frame, clipped = render_default(embedded_pipeline)
    pp = Preprocessor([str(PROJECT / "shaders")])

    def es_as_desktop(name):
        text = pp.preprocess(str(PROJECT / "shaders" / name), target="es300").text
        assert text.startswith("#version 300 es\n")
        assert not [line for line in text.splitlines() if line.strip().startswith("gl_ClipDistance")]
        return _Text("#version 330\n" + text[len("#version 300 es\n"):])

    handle = embedded_pipeline.cache.adhoc("tile_es_path", {"vertex": es_as_desktop("tile.vert"),
                                                            "fragment": es_as_desktop("tile.frag")})
    embedded_pipeline.overrides = {"tile": handle}
    embedded_pipeline.drawer.clip_nodata = False
    try:
        _, discarded = render_default(embedded_pipeline)
    finally:
        embedded_pipeline.overrides = {}
        embedded_pipeline.drawer.clip_nodata = True
    differ = (clipped[..., 3] > 0) != (discarded[..., 3] > 0)
    print(f"terrain masks differ in {int(differ.sum())} of {differ.size} pixels")
    assert differ.mean() <= 0.001, int(differ.sum())
    assert outside_dem(frame, discarded, embedded_pipeline.source.dem)["pixels"] == 0


# -- the ground's height ------------------------------------------------------------------------------

def cut_step(frame, position) -> dict:
    """The brightness / colour step across the terrain's far edge where background lies beyond it
    below the horizon: per column, the mean of the STEP_ROWS terrain rows from the top terrain
    pixel against the STEP_ROWS background rows above it (all ground rays: the sky column's centre
    ray points down there); the medians over those columns of |dL|, dL and mean |dRGB|."""
    camera = frame.camera
    w, h = camera.viewport
    dz = camera.ray_direction(camera.pixel_to_ndc(np.full(h, w / 2.0), np.arange(h) + 0.5))[:, 2]
    image = frame.image.astype(np.float64)
    lum = _luminance(frame.image)
    terrain = position[..., 3] > 0
    d_lum, d_rgb = [], []
    for x in range(w):
        rows = np.flatnonzero(terrain[:, x])
        if rows.size == 0 or rows[0] < STEP_ROWS:
            continue
        top = rows[0]
        below, above = slice(top, top + STEP_ROWS), slice(top - STEP_ROWS, top)
        if not terrain[below, x].all() or not (dz[above] < 0).all():
            continue
        d_lum.append(lum[below, x].mean() - lum[above, x].mean())
        d_rgb.append(np.abs(image[below, x].mean(axis=0) - image[above, x].mean(axis=0)).mean())
    if not d_lum:
        return {"columns": 0}
    return {"columns": len(d_lum), "lum": float(np.median(np.abs(d_lum))),
            "signed_lum": float(np.median(d_lum)), "rgb": float(np.median(d_rgb))}


def _steps_old_and_new(pipeline, camera, settings) -> dict:
    """cut_step with the ground at z = 0 (the old plane) and at the data's height (now)."""
    steps = {}
    try:
        for name, from_data in (("z0", False), ("data", True)):
            pipeline.ground_from_data = from_data
            frame = pipeline.render(camera, settings)
            steps[name] = cut_step(frame, pipeline.targets.gbuffer.read_all("position"))
            steps[name]["ground_z"] = pipeline.last_ground_height
    finally:
        pipeline.ground_from_data = True
    return steps


def _tile_data(heights_m, valid=None, lon=11.0, lat=47.0):
    from shaderkit.renderer.terrain.geo import tile_for_lonlat
    from shaderkit.renderer.terrain.heights import encode_heights
    from shaderkit.renderer.terrain.tiledata import TileData

    return TileData(tile_for_lonlat(lon, lat, 12), encode_heights(heights_m), None, valid)


def test_the_ground_height_is_the_cut_below_the_camera():
    """Pure numpy: the cut's samples (valid beside no data), not the tile's other heights; only
    those below the camera; never above it; the drawn tiles' median without a cut; 0 without tiles."""
    from shaderkit.renderer.gpu.passes_geometry import ground_height
    from shaderkit.renderer.terrain.geo import height_scale, latitude_of_y, tile_bounds

    heights = np.full((65, 65), 1000.0)
    heights[:, 39] = 1200.0       # the last valid column: the cut
    heights[33:, 39] = 800.0      # its southern half lower
    heights[:, 40:] = 300.0       # extrapolated over no data
    valid = np.ones((65, 65), dtype=bool)
    valid[:, 40:] = False
    tile = _tile_data(heights, valid)
    b = tile_bounds(tile.tile)
    sec = float(height_scale(latitude_of_y(0.5 * (b.ymin + b.ymax))))

    high_camera = 1e5
    assert math.isclose(ground_height([tile], high_camera), 1200.0 * sec, rel_tol=1e-3)  # 33 of 65 rows
    assert math.isclose(ground_height([tile], 1000.0 * sec), 800.0 * sec, rel_tol=1e-3)  # the lower half only
    assert ground_height([tile], 700.0 * sec) == 700.0 * sec - 1.0  # never above the camera
    plain = [_tile_data(np.full((65, 65), h)) for h in (300.0, 500.0, 900.0)]
    assert math.isclose(ground_height(plain, high_camera), 500.0 * sec, rel_tol=1e-3)
    assert ground_height([], high_camera) == 0.0


class PaintedGround(SourceWrapper):
    """A tile source whose tiles carry an ortho photo of one colour: the albedo of the ground
    plane beyond the data (atmosphere_bg.frag's GROUND_ALBEDO, read from the shader)."""

    def __init__(self, source):
        import re

        from .pipeline_support import PROJECT

        super().__init__(source)
        text = (PROJECT / "shaders" / "atmosphere_bg.frag").read_text()
        found = re.search(r"GROUND_ALBEDO = vec3\(([^)]*)\)", text)
        albedo = [float(v) for v in found.group(1).split(",")]
        self.ortho = np.empty((256, 256, 3), dtype=np.uint8)
        self.ortho[...] = np.rint(np.asarray(albedo) * 255.0).astype(np.uint8)

    def changed(self, data):
        from shaderkit.renderer.terrain.tiledata import TileData

        return TileData(data.tile, data.height_rgb, self.ortho, data.valid)


def test_the_cut_vanishes_where_the_terrain_is_the_ground(gl_ok, gl_context, shared_cache):  # noqa: F811
    """A flat plateau at 2000 m in the ground's own albedo, lit as the ground (normal +z): across
    its edge only the haze can differ, so the cut shows only where the ground is at another
    distance than the terrain's last pixels: at z = 0 (the reversed check), not at the cut's height."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera
    from shaderkit.renderer.scene.settings import RenderSettings
    from shaderkit.renderer.terrain.demtiles import DemTileSource
    from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world

    from .pipeline_support import analytic_dem

    lat0, lon0, alt = 47.0, 11.0, 2000.0
    dem = analytic_dem(lambda x, y: np.full_like(x * y, alt), lat0, lon0, 0.15, 0.1, 0.002, "plateau 2000 m")
    pipeline = Pipeline(gl_context, PaintedGround(DemTileSource(dem)), cache=shared_cache)
    camera = Camera(lat_lon_alt_to_world(lat0 - 0.05, lon0, alt + 1500.0),
                    lat_lon_alt_to_world(lat0 + 0.2, lon0, alt - 800.0), SIZE, 60.0)
    try:
        steps = _steps_old_and_new(pipeline, camera, RenderSettings())
    finally:
        pipeline.release()
    print(f"step at the cut, matched albedo: {steps}")
    new, old = steps["data"], steps["z0"]
    assert new["columns"] >= 0.9 * SIZE[0] and old["columns"] >= 0.9 * SIZE[0], steps
    assert math.isclose(new["ground_z"], alt / math.cos(math.radians(lat0)), rel_tol=1e-3), steps
    assert new["lum"] <= MATCHED_STEP_MAX[0] and new["rgb"] <= MATCHED_STEP_MAX[1], steps
    assert old["lum"] > 2 * MATCHED_STEP_MAX[0] and old["rgb"] > 2 * MATCHED_STEP_MAX[1], steps


def test_the_dolomites_edge_meets_a_ground_at_its_height(gl_ok, gl_context, shared_cache,  # noqa: F811
                                                          austria_dem_path):
    """The Austria DEM ends in the Dolomites at 1.5-2.4 km: from 46.3 N 11.5 E at 3500 m looking
    south (the render command's scene for this URL, its default sun), the step at the cut stays
    within DOLOMITES_STEP_MAX; the old ground at z = 0 does not."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.render import SceneRequest, build_scene
    from shaderkit.renderer.scene.settings import RenderSettings

    request = SceneRequest(size=SIZE, dem=str(austria_dem_path), url=DOLOMITES_VIEW)
    source, _, camera, settings = build_scene(RenderSettings(), request, log=lambda _m: None)
    pipeline = Pipeline(gl_context, source, cache=shared_cache)
    try:
        steps = _steps_old_and_new(pipeline, camera, settings)
    finally:
        pipeline.release()
    print(f"step at the Dolomites edge: {steps}")
    new, old = steps["data"], steps["z0"]
    assert new["columns"] >= 0.9 * SIZE[0], steps
    assert new["lum"] <= DOLOMITES_STEP_MAX[0] and new["rgb"] <= DOLOMITES_STEP_MAX[1], steps
    assert old["lum"] > DOLOMITES_STEP_MAX[0] and old["rgb"] > DOLOMITES_STEP_MAX[1], steps
