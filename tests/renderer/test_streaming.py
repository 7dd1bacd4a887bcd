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
