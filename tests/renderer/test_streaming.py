"""Streamed tiles (``Pipeline(..., streaming=True)``, the viewer's): a slow tile source never
slows a frame, missing tiles are stood in for and the picture completes once all have arrived;
the default pipeline (``render``, the goldens) still waits for every tile."""

from __future__ import annotations

import time

import numpy as np
import pytest

from .pipeline_support import *  # the embedded pipeline's fixtures
from .pipeline_support import TOLERANCES, compare, default_camera

pytestmark = pytest.mark.slow   # a deliberately slow tile source: ~10 s

DELAY_S = 0.3      # per fetch: a real wait, as a slow disk or server gives
FRAME_BUDGET_S = 0.25


class SlowSource:
    """A real tile source whose every fetch takes ``delay`` seconds longer."""

    def __init__(self, source, delay: float = DELAY_S):
        self.source, self.delay = source, delay
        self.fetches = 0

    def __getattr__(self, name):
        return getattr(self.source, name)

    def fetch(self, tile):
        self.fetches += 1
        time.sleep(self.delay)
        return self.source.fetch(tile)


def _same_picture(actual, expected):
    tolerance, allowed = TOLERANCES["default"]
    fraction, worst = compare(actual, expected, tolerance)
    assert fraction <= allowed, f"{fraction:.2%} of pixels off by more than {tolerance} (worst {worst})"


@pytest.mark.data
def test_streaming_frames_never_wait_and_the_picture_completes(gl_ok, shared_cache, embedded_source,
                                                               embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    expected = embedded_pipeline.render(camera).image
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source), cache=shared_cache, streaming=True)
    try:
        times, pending, drawn = [], [], []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            start = time.perf_counter()
            frame = pipeline.render(camera)
            times.append(time.perf_counter() - start)
            pending.append(frame.stats.pending)
            drawn.append(frame.stats.tiles)
            if frame.stats.pending == 0:
                break
            time.sleep(0.05)
        assert pending[0] > 0 and pending[-1] == 0, pending
        assert len(pending) > 3, "the tiles came in over several frames"
        slow = [round(t, 3) for t, p in zip(times, pending) if p and t > FRAME_BUDGET_S]
        assert not slow, f"frames waited on tiles: {slow} s ({times})"
        assert drawn[0] < drawn[-1] and drawn == sorted(drawn), f"tiles appear as they arrive: {drawn}"
        _same_picture(frame.image, expected)
        assert frame.tiles == embedded_pipeline.last_frame.tiles, "the blocking frame's tiles, in its order"
        again = pipeline.render(camera)   # nothing left to load: no fetch, the same picture
        assert again.stats.pending == 0 and np.array_equal(again.image, frame.image)
    finally:
        pipeline.release()


@pytest.mark.data
def test_a_missing_tile_draws_its_loaded_ancestor(gl_ok, shared_cache, embedded_source):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source, 0.0), cache=shared_cache, streaming=True)
    try:
        wanted = list(pipeline._selected(camera, pipeline_settings())[1])
        parent = wanted[0].parent()
        pipeline.loader.put(embedded_source.fetch(parent))   # only the parent is loaded
        pipeline.source.delay = 1.0                           # the children take long
        frame = pipeline.render(camera)
        assert frame.stats.pending == len(wanted)
        assert parent in frame.tiles and not set(frame.tiles) & set(wanted)
        assert frame.stats.tiles >= 1
    finally:
        pipeline.source.delay = 0.0
        pipeline.release()


@pytest.mark.data
def test_a_coarse_stand_in_loads_without_the_apron_and_is_not_kept_as_the_tile(
        gl_ok, shared_cache, embedded_source, embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source, 0.0), cache=shared_cache, streaming=True)
    try:
        wanted = list(pipeline._selected(camera, pipeline_settings())[1])
        parent = wanted[0].parent()
        pipeline.loader.request([], coarse=[parent])
        assert pipeline.loader.wait_idle(30) and pipeline.source.fetches == 1, "one fetch, no neighbour"
        assert pipeline.loader.get(parent) is None and pipeline.loader.stand_in(parent)[2]
        pipeline.source.delay = 1.0
        frame = pipeline.render(camera)
        assert parent in frame.tiles and parent in pipeline._coarse_textures()
        pipeline.full_textures([pipeline.loader.stand_in(parent)[0]])   # as a blocking frame does
        assert parent not in pipeline._coarse_textures() and parent not in pipeline.textures._items
    finally:
        pipeline.source.delay = 0.0
        pipeline.release()


def pipeline_settings():
    from shaderkit.renderer.scene.settings import RenderSettings

    return RenderSettings()


@pytest.mark.data
def test_the_default_pipeline_still_waits_for_every_tile(gl_ok, shared_cache, embedded_source,
                                                         embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    expected = embedded_pipeline.render(camera)
    assert embedded_pipeline.loader is None and expected.stats.pending == 0
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source, 0.02), cache=shared_cache)
    try:
        first = pipeline.render(camera)   # the first frame: complete
        assert first.stats.pending == 0 and first.tiles == expected.tiles
        assert np.array_equal(first.image, expected.image)
    finally:
        pipeline.release()
    streamed = Pipeline(gl_ok, SlowSource(embedded_source, 0.02), cache=shared_cache, streaming=True)
    try:   # a streaming pipeline asked to wait: the blocking frame, and its tiles count as loaded
        waited = streamed.render(camera, wait=True)
        assert waited.stats.pending == 0 and np.array_equal(waited.image, expected.image)
        fetches = streamed.source.fetches
        assert streamed.render(camera).stats.pending == 0 and streamed.source.fetches == fetches
    finally:
        streamed.release()


# -- issue 16's leftovers: the first frame at once, coarse stand-ins first, no holes after a jump ----
class NoTiles(SlowSource):
    """The source with every tile empty: the pipeline draws the sky alone."""

    def fetch(self, tile):
        from shaderkit.renderer.terrain.tiledata import TileData

        return TileData(tile)


def _holes(image, sky, terrain) -> float:
    """The share of the blocking frame's terrain pixels that show the bare sky."""
    return float((np.all(image == sky, axis=-1) & terrain).sum() / max(terrain.sum(), 1))


def _sky_and_terrain(gl, cache, source, camera, expected):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    bare = Pipeline(gl, NoTiles(source, 0.0), cache=cache)
    try:
        sky = bare.render(camera).image
    finally:
        bare.release()
    return sky, np.any(expected != sky, axis=-1)


FIRST_FRAME_S = 0.25   # a streamed first frame, 0.3 s per fetch: no fetch is waited for
JUMP_HOLES = 0.01      # after a jump, at most this share of the terrain shows sky (0.4 % measured:
                       # the coarse tiles' silhouettes; 4 % before coarse-first)


@pytest.mark.data
def test_the_first_frame_is_the_sky_at_once_then_coarse_tiles_then_the_details(
        gl_ok, shared_cache, embedded_source, embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    expected = embedded_pipeline.render(camera).image
    sky, terrain = _sky_and_terrain(gl_ok, shared_cache, embedded_source, camera, expected)
    assert terrain.mean() > 0.3 and sky.mean() > 20, "a lit sky, terrain over a third of the frame"
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source), cache=shared_cache, streaming=True)
    try:
        start = time.perf_counter()
        first = pipeline.render(camera)
        assert time.perf_counter() - start < FIRST_FRAME_S
        assert first.stats.tiles == 0 and first.stats.pending > 0 and np.array_equal(first.image, sky)
        holes, pending = [], []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            frame = pipeline.render(camera)
            holes.append(_holes(frame.image, sky, terrain))
            pending.append(frame.stats.pending)
            if not frame.stats.pending:
                break
            time.sleep(0.05)
        assert pending[-1] == 0, pending
        covered = next(i for i, h in enumerate(holes) if h <= JUMP_HOLES)
        assert pending[covered] > 0, f"coarse tiles covered the view before the details came: {holes}"
        _same_picture(frame.image, expected)
    finally:
        pipeline.release()


@pytest.mark.data
def test_after_a_jump_coarse_tiles_stand_in_and_the_picture_refines(gl_ok, shared_cache, embedded_source,
                                                                    embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.presets import preset_camera

    here, there = default_camera(), preset_camera("jacksboro_escarpment", default_camera().viewport)
    expected = embedded_pipeline.render(there).image
    sky, terrain = _sky_and_terrain(gl_ok, shared_cache, embedded_source, there, expected)
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source), cache=shared_cache, streaming=True)
    try:
        pipeline.render(here)
        assert pipeline.loader.wait_idle(60) and pipeline.render(here).stats.pending == 0
        holes, pending = [], []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:   # the jump: the new view's details are not loaded
            start = time.perf_counter()
            frame = pipeline.render(there)
            assert time.perf_counter() - start < FRAME_BUDGET_S or not frame.stats.pending
            holes.append(_holes(frame.image, sky, terrain))
            pending.append(frame.stats.pending)
            if not frame.stats.pending:
                break
            time.sleep(0.05)
        assert pending[0] > 0 and pending[-1] == 0, pending
        assert max(holes) <= JUMP_HOLES, f"holes while the details streamed: {holes}"
        _same_picture(frame.image, expected)
        assert frame.tiles == embedded_pipeline.last_frame.tiles
    finally:
        pipeline.release()
