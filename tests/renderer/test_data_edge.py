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
"""

from __future__ import annotations

import math

import numpy as np

from .pipeline_support import (  # noqa: F401
    MasksDropped,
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
