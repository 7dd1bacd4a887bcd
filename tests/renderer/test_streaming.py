"""Streamed tiles (``Pipeline(..., streaming=True)``, the viewer's): a slow tile source never
slows a frame, missing tiles are stood in for and the picture completes once all have arrived;
the default pipeline (``render``, the goldens) still waits for every tile."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from .pipeline_support import *  # the embedded pipeline's fixtures
from .pipeline_support import TOLERANCES, compare, default_camera

pytestmark = pytest.mark.slow   # a deliberately slow tile source: ~10 s

DELAY_S = 0.3      # per fetch: a real wait, as a slow disk or server gives
FRAME_BUDGET_S = 0.25   # the median streamed frame (llvmpipe, 160x90: 20-60 ms measured)
FRAME_LIMIT_S = 1.0     # any streamed frame (a machine under load: 0.37 s seen); that no frame
                        # waits on I/O is asserted by count: no fetch on the frame's thread


class SlowSource:
    """A real tile source whose every fetch takes ``delay`` seconds longer; counts the fetches
    made on the frame's (main) thread, where a streaming frame must make none."""

    def __init__(self, source, delay: float = DELAY_S):
        self.source, self.delay = source, delay
        self.fetches = 0
        self.frame_thread_fetches = 0

    def __getattr__(self, name):
        return getattr(self.source, name)

    def fetch(self, tile):
        self.fetches += 1
        self.frame_thread_fetches += threading.current_thread() is threading.main_thread()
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
        streamed = [t for t, p in zip(times, pending) if p]
        assert pipeline.source.frame_thread_fetches == 0, "a frame fetched"
        assert np.median(streamed) < FRAME_BUDGET_S and max(streamed) < FRAME_LIMIT_S, times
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


def _terrain(pipeline) -> np.ndarray:
    """The pixels of the last (deferred) frame that show terrain: the G-buffer's position w is the
    clear value -1 where no tile was drawn (the picture there may be sky or the ground plane)."""
    return pipeline.targets.gbuffer.read_all("position")[..., 3] >= 0


def _holes(pipeline, terrain) -> float:
    """The share of the blocking frame's terrain pixels that show no terrain in the last frame."""
    return float((terrain & ~_terrain(pipeline)).sum() / max(terrain.sum(), 1))


def _sky(gl, cache, source, camera):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    bare = Pipeline(gl, NoTiles(source, 0.0), cache=cache)
    try:
        return bare.render(camera).image
    finally:
        bare.release()


FIRST_FRAME_S = 0.25   # a streamed first frame, 0.3 s per fetch: no fetch is waited for
JUMP_HOLES = 0.01      # after a jump, at most this share of the terrain shows sky (0.4 % measured:
                       # the coarse tiles' silhouettes; 4 % before coarse-first)


@pytest.mark.data
def test_the_first_frame_is_the_sky_at_once_then_coarse_tiles_then_the_details(
        gl_ok, shared_cache, embedded_source, embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    expected = embedded_pipeline.render(camera).image
    terrain = _terrain(embedded_pipeline)
    sky = _sky(gl_ok, shared_cache, embedded_source, camera)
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
            holes.append(_holes(pipeline, terrain))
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
    terrain = _terrain(embedded_pipeline)
    pipeline = Pipeline(gl_ok, SlowSource(embedded_source), cache=shared_cache, streaming=True)
    try:
        pipeline.render(here)
        assert pipeline.loader.wait_idle(60) and pipeline.render(here).stats.pending == 0
        holes, pending = [], []
        deadline = time.monotonic() + 60
        times = []
        while time.monotonic() < deadline:   # the jump: the new view's details are not loaded
            start = time.perf_counter()
            frame = pipeline.render(there)
            times.append(time.perf_counter() - start)
            holes.append(_holes(pipeline, terrain))
            pending.append(frame.stats.pending)
            if not frame.stats.pending:
                break
            time.sleep(0.05)
        assert pending[0] > 0 and pending[-1] == 0, pending
        assert pipeline.source.frame_thread_fetches == 0, "a frame fetched"
        streamed = [t for t, p in zip(times, pending) if p]
        assert np.median(streamed) < FRAME_BUDGET_S and max(streamed) < FRAME_LIMIT_S, times
        assert max(holes) <= JUMP_HOLES, f"holes while the details streamed: {holes}"
        _same_picture(frame.image, expected)
        assert frame.tiles == embedded_pipeline.last_frame.tiles
    finally:
        pipeline.release()


# -- issue 16's leftovers: a streamed view completes as fast as one blocking fetch ------------------
class CountingSource(SlowSource):
    """A slow source that records each fetch's tile and the most fetches at once."""

    def __init__(self, source, delay: float = DELAY_S, fail=()):
        super().__init__(source, delay)
        self.fail = set(fail)
        self.tiles, self.at_once, self.most_at_once = [], 0, 0
        self._lock = threading.Lock()

    def fetch(self, tile):
        from shaderkit.renderer.errors import TileServerError

        with self._lock:
            self.tiles.append(tile)
            self.at_once += 1
            self.most_at_once = max(self.most_at_once, self.at_once)
        try:
            time.sleep(self.delay)
            if tile in self.fail:
                raise TileServerError(f"test://{tile}", "refused")
            return self.source.fetch(tile)
        finally:
            with self._lock:
                self.at_once -= 1


def _first_tile_and_west(source):
    from shaderkit.renderer.scene.selection import select_tiles
    from shaderkit.renderer.terrain.apron import neighbour_ids
    from shaderkit.renderer.terrain.geo import TileId

    s = pipeline_settings()
    tile = TileId(*select_tiles(default_camera(), quality=s.quality, source=source, sort=s.sort,
                                max_tiles=s.max_tiles).tiles[0])
    return tile, neighbour_ids(tile)["west"]


@pytest.mark.data
def test_neighbours_load_in_parallel_once_each_and_serve_every_tile_beside_them(embedded_source):
    from shaderkit.renderer.terrain.apron import neighbour_ids
    from shaderkit.renderer.terrain.streaming import TileLoader

    tile, west = _first_tile_and_west(embedded_source)
    source = CountingSource(embedded_source, 0.5)
    loader = TileLoader(source, workers=4)
    try:
        loader.request([tile])
        assert loader.wait_idle(30) and loader.ready(tile)
        # the tile, then its four neighbours at once (they were fetched one after another)
        assert source.tiles[0] == tile and len(source.tiles) == 5 and source.most_at_once == 4
        data, known = loader.get(tile)
        assert set(known) == {tile, *neighbour_ids(tile).values()} and all(known.values())
        loader.request([tile, west])   # beside it: the two tiles share two neighbours and each other
        assert loader.wait_idle(30) and loader.ready(west)
        assert len(source.tiles) == len(set(source.tiles)) == 8, "each tile fetched once"
        assert loader.get(west)[1][tile] is data, "the ready tile serves as the neighbour"
        assert loader.fetches == 8 and loader.pending == 0
    finally:
        loader.close()


@pytest.mark.data
def test_a_neighbour_that_fails_is_extrapolated_and_a_tile_that_fails_is_raised(embedded_source):
    from shaderkit.renderer.errors import TileServerError
    from shaderkit.renderer.terrain.streaming import TileLoader

    tile, west = _first_tile_and_west(embedded_source)
    source = CountingSource(embedded_source, 0.0, fail=[west])
    loader = TileLoader(source, workers=4)
    try:
        loader.request([tile])
        assert loader.wait_idle(30) and loader.get(tile)[1][west] is None   # extrapolated
        loader.raise_error()   # a neighbour's failure is no error
        loader.request([west])
        assert loader.wait_idle(30) and loader.get(west) is None
        with pytest.raises(TileServerError):
            loader.raise_error()
        source.fail.clear()
        loader.request([west])   # asked again by the next request
        assert loader.wait_idle(30) and loader.ready(west)
    finally:
        loader.close()


COMPLETE_SLACK = (1.25, 0.5)   # streamed complete <= blocking * 1.25 + 0.5 s (equal measured)


@pytest.mark.data
def test_a_streamed_view_completes_as_fast_as_a_blocking_fetch_fetching_each_tile_once(
        gl_ok, shared_cache, embedded_source, embedded_pipeline):
    from shaderkit.renderer.gpu.pipeline import Pipeline

    camera = default_camera()
    expected = embedded_pipeline.render(camera)
    blocking_source = CountingSource(embedded_source)
    blocking = Pipeline(gl_ok, blocking_source, cache=shared_cache)
    try:
        start = time.perf_counter()
        blocking.render(camera)
        blocking_s = time.perf_counter() - start
    finally:
        blocking.release()
    source = CountingSource(embedded_source)
    streamed = Pipeline(gl_ok, source, cache=shared_cache, streaming=True)
    try:
        start = time.perf_counter()
        deadline = start + 60
        while (frame := streamed.render(camera)).stats.pending and time.perf_counter() < deadline:
            time.sleep(0.02)
        streamed_s = time.perf_counter() - start
    finally:
        streamed.release()
    assert frame.stats.pending == 0 and frame.tiles == expected.tiles
    scale, plus = COMPLETE_SLACK
    assert streamed_s <= blocking_s * scale + plus, f"streamed {streamed_s:.2f} s, blocking {blocking_s:.2f} s"
    assert len(source.tiles) == len(set(source.tiles)), "no tile or neighbour fetched twice"
    assert set(blocking_source.tiles) <= set(source.tiles), "the same tiles and neighbours"
    wanted = set(expected.tiles)
    for extra in set(source.tiles) - set(blocking_source.tiles):   # only the coarse stand-ins
        assert any(extra.z < t.z and (t.x >> (t.z - extra.z), t.y >> (t.z - extra.z)) == (extra.x, extra.y)
                   for t in wanted), extra
