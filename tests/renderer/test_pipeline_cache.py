"""ProgramCache: compile on first use only, one Program per program hash, hot reload at frame
boundaries that keeps the last good program, UBO bindings after every relink."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np
import pytest

from shaderkit.programs import ManifestError
from shaderkit.renderer.gpu.pipeline import DEFAULT_MANIFEST, Pipeline
from shaderkit.renderer.gpu.program_cache import ProgramCache
from shaderkit.renderer.scene.settings import OVERLAY_NAMES, RenderSettings
from shaderkit.renderer.scene.ubo_blocks import TERRAIN_BLOCKS

from .pipeline_support import default_camera, embedded_source, gl_ok  # noqa: F401

pytestmark = pytest.mark.usefixtures("gl_ok")


@pytest.fixture
def shader_copy(tmp_path) -> Path:
    """A private copy of shaders/ to break and fix."""
    root = tmp_path / "shaders"
    shutil.copytree(Path(DEFAULT_MANIFEST).parent, root)
    return root


def _edit(path: Path, old: str, new: str) -> int:
    """Replace the line containing ``old``; returns its 1-based line number."""
    lines = path.read_text().split("\n")
    index = next(i for i, line in enumerate(lines) if old in line)
    lines[index] = lines[index].replace(old, new)
    path.write_text("\n".join(lines))
    return index + 1


def test_switching_overlays_compiles_each_program_once(gl_context, embedded_source):
    cache = ProgramCache(gl_context, DEFAULT_MANIFEST)
    pipeline = Pipeline(gl_context, embedded_source, cache=cache)
    camera = default_camera((64, 36))
    base = RenderSettings(shadow_map_size=128)
    try:
        for mode in OVERLAY_NAMES:
            pipeline.render(camera, base.for_overlay(mode))
        compiled = cache.stats.compiles
        assert compiled == len(cache.compiled) < len(cache.handles), "keys with equal texts share"
        for mode in reversed(list(OVERLAY_NAMES)):
            frame = pipeline.render(camera, base.for_overlay(mode))
            assert (frame.stats.compiles, frame.stats.driver_link_ms, frame.stats.driver_first_draw_ms) \
                == (0, 0.0, 0.0), f"overlay {mode} recompiled something"
        assert cache.stats.compiles == compiled and cache.stats.failures == 0
        # compose does not read overlays 1-5: all six share overlay 0's compose program
        compose = {cache.get("compose", {"OVERLAY_MODE": m}).program for m in range(6)}
        assert len(compose) == 1
    finally:
        pipeline.release()


def test_equal_program_hash_shares_one_program(gl_context):
    cache = ProgramCache(gl_context, DEFAULT_MANIFEST)
    try:
        a = cache.get("compose", {"OVERLAY_MODE": 0})
        b = cache.get("compose", {"OVERLAY_MODE": 3})                          # tile-stage overlay
        c = cache.get("compose", {"OVERLAY_MODE": 1})                          # tile-stage overlay
        assert len({a.key, b.key, c.key}) == 3
        assert a.program_hash == b.program_hash == c.program_hash
        assert a.program is b.program is c.program
        assert (cache.stats.compiles, cache.stats.shared) == (1, 2)
        d = cache.get("compose", {"OVERLAY_MODE": 101})
        assert d.program_hash != a.program_hash and cache.stats.compiles == 2
        assert cache.get("compose", {"OVERLAY_MODE": 3}) is b and cache.stats.compiles == 2
        # OVERLAY_POSTSHADING is read only by the compose overlays (>= 100): not a variant below
        with pytest.raises(ManifestError, match=r"OVERLAY_POSTSHADING applies only when OVERLAY_MODE in "
                                                r"\[100, 101, 102, 103\] \(.*programs.toml:\d+:\d+\)"):
            cache.get("compose", {"OVERLAY_MODE": 0, "OVERLAY_POSTSHADING": 1})
        with pytest.raises(ManifestError, match="did you mean OVERLAY_MODE"):
            cache.get("tile", {"OVERLAY_MOD": 1})
        with pytest.raises(ManifestError, match="not one of its values"):
            cache.get("tile", {"OVERLAY_MODE": 7})
    finally:
        cache.release()


def test_broken_edit_keeps_the_last_good_program_and_reports_file_line(
        gl_context, embedded_source, shader_copy, caplog):
    cache = ProgramCache(gl_context, str(shader_copy / "programs.toml"))
    pipeline = Pipeline(gl_context, embedded_source, cache=cache)
    camera = default_camera((64, 36))
    try:
        good = pipeline.render(camera, RenderSettings()).image
        handle = cache.get("tile", {"OVERLAY_MODE": 0, "NORMAL_MODE": 1, "CURTAIN_MODE": 1,
                                    "OCTAHEDRAL_ENCODER": 1})
        program, generation = handle.program, handle.generation
        tile_frag = shader_copy / "tile.frag"
        line = _edit(tile_frag, "texout_albedo = albedo;", "texout_albedo = albedo_missing;")
        with caplog.at_level(logging.ERROR, logger="shaderkit.renderer"):
            for _ in range(3):  # a client retrying every frame
                cache.reload_from_disk([str(tile_frag)])
                report = cache.swap()
                assert handle.key in report.failed and not report.swapped
                frame = pipeline.render(camera, RenderSettings())
        assert handle.program is program and handle.generation == generation
        assert f"tile.frag:{line}:" in handle.error and "albedo_missing" in handle.error
        assert np.array_equal(frame.image, good), "the frame still uses the last good program"
        logged = [r for r in caplog.records if "albedo_missing" in r.getMessage()]
        assert len(logged) == 1, "one log entry per distinct message"

        _edit(tile_frag, "texout_albedo = albedo_missing;", "texout_albedo = albedo;")
        cache.reload_from_disk([str(tile_frag)])
        report = cache.swap()
        assert report.ok and handle.error is None
        # the fixed text equals the first: its program is still cached, nothing compiles
        assert handle.program is program and report.compiled == 0
    finally:
        pipeline.release()


def test_ubo_bindings_are_set_again_after_a_recompile(gl_context, embedded_source, shader_copy):
    cache = ProgramCache(gl_context, str(shader_copy / "programs.toml"))
    pipeline = Pipeline(gl_context, embedded_source, cache=cache)
    camera = default_camera((64, 36))
    try:
        before = pipeline.render(camera, RenderSettings()).image
        compose = pipeline.programs_for(RenderSettings())["compose"]
        old_program = compose.program
        _edit(shader_copy / "compose.frag", "out_color = vec4(colour, 1.0);", "out_color = vec4(colour.bgr, 1.0);")
        cache.reload_from_disk([str(shader_copy / "compose.frag")])
        assert compose.program is old_program, "nothing swaps before the frame boundary"
        after = pipeline.render(camera, RenderSettings()).image  # swap() runs first
        assert pipeline.programs_for(RenderSettings())["compose"] is compose, "a stable handle"
        assert compose.program is not old_program and compose.generation == 1
        bindings = {b.name: compose.program[b.name].binding for b in TERRAIN_BLOCKS
                    if b.name in compose.program}
        assert bindings == {"shared_config": 0, "camera_config": 1}
        # the new program reads the right blocks: the same frame, channels swapped
        assert np.array_equal(after, before[..., ::-1])
        # what the rebinding prevents: a fresh link leaves every block at binding 0
        raw = gl_context.program(vertex_shader=compose.units["vertex"].text,
                                 fragment_shader=compose.units["fragment"].text)
        assert raw["camera_config"].binding == 0
        raw.release()
    finally:
        pipeline.release()


def test_server_shaped_reload_swaps_at_the_frame_boundary(gl_context, shader_copy):
    from shaderkit.programs import load_manifest
    from shaderkit.variants import VariantResolver

    cache = ProgramCache(gl_context, DEFAULT_MANIFEST)
    try:
        handle = cache.get("atmosphere_bg")
        old = handle.program
        _edit(shader_copy / "atmosphere_bg.frag", "highp float ray_length = 2000.0;",
              "highp float ray_length = 1000.0;")
        build = VariantResolver(load_manifest(str(shader_copy / "programs.toml"))).resolve(handle.key, "gl330")
        assert build.program_hash != handle.program_hash
        cache.reload({build.program_hash: build.units}, {handle.key: build.program_hash}, revision=7)
        assert handle.program is old
        report = cache.swap()
        assert report.swapped == [handle.key] and report.revision == 7 and handle.program is not old
        forged = "0" * 64  # texts that do not hash to what the revision claims
        cache.reload({forged: build.units}, {handle.key: forged}, revision=8)
        cache.reload({}, {handle.key: forged}, revision=9)
        assert cache.swap().swapped == [] and handle.program_hash == build.program_hash
    finally:
        cache.release()
