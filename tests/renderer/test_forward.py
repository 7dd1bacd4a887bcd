"""The forward pipeline (FORWARD_SHADING, ``RenderSettings.forward``) against the deferred one.

Both run the same shading code (shaders/terrain_shading.glsl) on the same rasterised
fragments (same tiles, order, depth test), so the pictures differ only by what the G-buffer
round trip does to the deferred inputs:

* normals: the deferred path stores a 2 x 16-bit octahedral code (decoded to unit length;
  the forward path normalises the varying instead): angle error ~1e-4 rad, so n.L and the
  specular term move by ~1e-4, i.e. a fraction of one 8-bit step;
* positions and distances: RGBA32F, bit-exact copies of the varyings (no difference);
* albedo: RGB8 (exact on llvmpipe for the ortho texture, whose RGB8 filtering already returns
  8-bit values; elsewhere <= 0.5 / 255 before lighting).  A tile overlay (OVERLAY_MODE 1-5)
  computes the albedo in float: there the G-buffer's rounding moves most pixels by one step
  (measured: max 1, ~37 % of the pixels for overlay 1), so only the step bound applies;
* the sky row: compose reads it at its interpolated texcoords, forward at gl_FragCoord.y / H
  (the same texel centre up to float rounding).

So a pixel can change only where a value sits next to an 8-bit rounding boundary: the bound is
BOUND_LSB steps per channel anywhere and at most BOUND_FRACTION of the pixels differing at all
(measured on llvmpipe: max 1 step, ~0.15 % of the pixels, phong off bit-identical); the sky
is identical (the same texel written by both).
"""

from __future__ import annotations

import numpy as np
import pytest

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.scene.settings import RenderSettings, set_fields

from .pipeline_support import *  # the embedded pipeline's fixtures (pytest looks for them here)
from .pipeline_support import SMALL, default_camera

pytestmark = pytest.mark.usefixtures("gl_ok")

BOUND_LSB = 2
BOUND_FRACTION = 0.01


def _pair(pipeline, camera, settings):
    deferred = pipeline.render(camera, settings)
    sky = pipeline.targets.gbuffer.read_all("position")[..., 3] < 0
    forward = pipeline.render(camera, settings.replace(forward=True))
    return deferred, forward, sky


def _check(deferred, forward, sky, fraction=BOUND_FRACTION):
    assert "background" in forward.stats.stages_ms and "compose" not in forward.stats.stages_ms
    assert "compose" in deferred.stats.stages_ms
    diff = np.abs(deferred.image.astype(np.int16) - forward.image.astype(np.int16))
    assert 0.05 < sky.mean() < 0.95, "the view shows sky and terrain"
    assert diff.max() <= BOUND_LSB, f"max channel difference {diff.max()}"
    assert (diff > 0).any(axis=-1).mean() <= fraction
    assert np.array_equal(deferred.image[sky], forward.image[sky]), "sky pixels are the same texel"
    return diff


@pytest.mark.parametrize("settings", [RenderSettings(), RenderSettings(phong=False),
                                      RenderSettings(normal_mode=0), RenderSettings(overlay=1)],
                         ids=["phong", "flat", "fragment-normals", "overlay-normals"])
def test_forward_matches_deferred_on_the_embedded_dem(embedded_pipeline, settings):
    deferred, forward, sky = _pair(embedded_pipeline, default_camera(), settings)
    diff = _check(deferred, forward, sky, 1.0 if settings.overlay else BOUND_FRACTION)
    if not settings.phong:  # unlit: no normal enters the shading, nothing is quantised
        assert diff.max() == 0


@pytest.mark.parametrize("preset_name", ["grossglockner", "karwendel"])
def test_forward_matches_deferred_on_austria(gl_context, shared_cache, austria_source, preset_name):
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.presets import preset_camera

    pipeline = Pipeline(gl_context, austria_source, cache=shared_cache)
    try:
        _check(*_pair(pipeline, preset_camera(preset_name, SMALL), RenderSettings()))
    finally:
        pipeline.release()


def test_the_forward_set_and_its_constraint(embedded_pipeline):
    assert set_fields("pipeline", "forward") == {"forward": True}
    camera = default_camera()
    forward = RenderSettings(forward=True)
    assert embedded_pipeline.is_forward(forward)
    handles = embedded_pipeline.programs_for(forward)
    default = embedded_pipeline.programs_for(RenderSettings())
    assert handles["tile"].program_hash != default["tile"].program_hash
    assert handles["compose"].program_hash != default["compose"].program_hash
    # effects need the G-buffer: there the axis keeps its default and the frame is deferred
    for effects in (set_fields("ssao", "horizon"), set_fields("shadows", "raymarch"), {"overlay": 101},
                    {"height_lines": 2}, {"compact_gbuffer": True}):
        settings = forward.replace(**effects)
        assert not embedded_pipeline.is_forward(settings), effects
        plain = RenderSettings().replace(**effects)
        assert embedded_pipeline.programs_for(settings)["tile"].program_hash == \
            embedded_pipeline.programs_for(plain)["tile"].program_hash
    frame = embedded_pipeline.render(camera, forward.replace(**set_fields("ssao", "horizon")))
    assert "compose" in frame.stats.stages_ms and "ssao" in frame.stats.stages_ms


def test_picking_after_a_forward_frame_is_refused(embedded_pipeline):
    embedded_pipeline.render(default_camera(), RenderSettings(forward=True))
    with pytest.raises(UsageError, match="G-buffer"):
        embedded_pipeline.pick(80, 60)
    embedded_pipeline.render(default_camera(), RenderSettings())
    embedded_pipeline.pick(80, 60)
