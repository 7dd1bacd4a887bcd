"""SSAO and shadow variants (REFERENCE.md section 7, report sections 4.2 and 4.3) and the compact
G-buffer: value ranges, what a fix may change, cascade skipping, reconstruction precision,
agreement with the CPU ground truth, and every new variant on gl330 and es300."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import shaderkit
from tests.conftest import unavailable

from .pipeline_support import SMALL, default_camera, embedded_pipeline, embedded_source, gl_ok, shared_cache  # noqa: F401

SHADERS = Path(__file__).resolve().parents[2] / "shaders"
LOW_SUN = (0.6, 0.55, -0.58, 0.0)  # ~35 deg elevation: long shadows on the embedded ridges
SSAO_VARIANTS = {
    "original": {}, "blur_fix": {"ssao_blur_fix": True}, "sample_falloff": {"ssao_sample_falloff": True},
    "half_res": {"ssao_half_res": True, "ssao_blur_fix": True}, "horizon": {"ssao_method": "horizon"},
    "compact": {"compact_gbuffer": True, "ssao_half_res": True},
}


def _settings(**kw):
    from shaderkit.renderer.scene.settings import RenderSettings

    return RenderSettings(**kw)


def _read_r8(texture) -> np.ndarray:
    w, h = texture.size
    return np.frombuffer(texture.read(), np.uint8).reshape(h, w)[::-1] / 255.0


@pytest.mark.parametrize("name", sorted(SSAO_VARIANTS))
def test_ssao_variants_stay_in_range_and_leave_the_sky_alone(gl_ok, embedded_pipeline, name):
    camera = default_camera()
    plain = embedded_pipeline.render(camera, _settings())
    sky = embedded_pipeline.targets.gbuffer.read_all("position")[..., 3] < 0
    frame = embedded_pipeline.render(camera, _settings(ssao=True, **SSAO_VARIANTS[name]))
    ao = _read_r8(embedded_pipeline.targets.ssao[0].texture)
    assert ao.shape == sky.shape and 0.0 <= ao.min() and ao.max() <= 1.0
    assert sky.any() and (~sky).any()
    assert np.array_equal(frame.image[sky], plain.image[sky])
    assert np.ptp(ao[~sky]) > 0.05  # it did occlude something


def _top_down_camera():
    from shaderkit.renderer.scene.camera import Camera

    eye = np.asarray(default_camera().position, dtype=np.float64) + (9000.0, 13000.0, 2500.0)
    return Camera(eye, eye + (0.0, 1.0, -1000.0), SMALL, 60.0)


def test_cascade_skipping_draws_fewer_cascades_top_down(gl_ok, embedded_pipeline):
    camera = _top_down_camera()
    full = embedded_pipeline.render(camera, _settings(csm=True, shadow_map_size=256))
    skip = embedded_pipeline.render(camera, _settings(csm=True, shadow_map_size=256, csm_skip_empty=True))
    assert full.stats.cascades_drawn == 4
    assert 1 <= skip.stats.cascades_drawn < 4
    assert np.array_equal(full.image, skip.image)  # the skipped cascades were never looked up


def test_far_fix_changes_only_pixels_beyond_the_last_cascades_fade_start(gl_ok, gl_context, shared_cache,  # noqa: F811
                                                                        embedded_source):  # noqa: F811
    """The original fades the term to shadowed from the last cascade's middle (55 km view depth)
    to its far plane (100 km) and shadows all beyond; the fix fades to lit and lights beyond.
    The scene needs terrain on both sides of 55 .. 100 km, more than the embedded DEM's ~40 km:
    its masks are dropped, so the heights clamped beyond its edge are drawn as before (the
    renderer cuts them since issue 15, item 3b)."""
    from shaderkit.renderer.gpu.pipeline import Pipeline
    from shaderkit.renderer.scene.camera import Camera

    from .pipeline_support import MasksDropped

    target = np.asarray(default_camera().target, dtype=np.float64)
    eye = target + (-70000.0, -70000.0, 9000.0)  # the DEM spans ~40 km: its far half lies past 100 km
    camera = Camera(eye, target, SMALL, 60.0)
    base = _settings(csm=True, shadow_map_size=256, sun_light_dir=LOW_SUN)
    pipeline = Pipeline(gl_context, MasksDropped(embedded_source), cache=shared_cache)
    try:
        original = pipeline.render(camera, base)
        pos = pipeline.targets.gbuffer.read_all("position")
        fixed = pipeline.render(camera, base.replace(csm_far_fix=True))
    finally:
        pipeline.release()
    depth = -(pos[..., :3].astype(np.float64) @ camera.view_rotation()[:3, :3].T)[..., 2]
    changed = (original.image != fixed.image).any(axis=-1)
    from shaderkit.renderer.gpu.shadows import CASCADE_PLANES

    fade_start = (CASCADE_PLANES[3] + CASCADE_PLANES[4]) / 2.0
    terrain = pos[..., 3] > 0
    far = terrain & (depth > CASCADE_PLANES[4])
    assert far.any() and (terrain & (depth < fade_start)).any()
    assert changed[far].mean() > 0.5  # shadowed -> lit (the rest had no sun-facing light to lose)
    assert not (changed & (depth < fade_start - 100.0)).any()


def test_compact_gbuffer_reconstructs_the_rgba32f_positions(gl_ok, embedded_pipeline):
    from shaderkit.renderer.gpu.compact_gbuffer import reconstruct_positions

    camera = default_camera()
    plain = embedded_pipeline.render(camera, _settings())
    pos = embedded_pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    normals = embedded_pipeline.targets.gbuffer.read_all("normal")
    compact = embedded_pipeline.render(camera, _settings(compact_gbuffer=True))
    rebuilt = reconstruct_positions(camera, embedded_pipeline.targets.gbuffer.read_depth())
    # where the depth tests kept different surfaces (ties at seams and curtains: the normals
    # differ) the positions differ by construction; those are counted, the rest measured
    same_surface = (embedded_pipeline.targets.gbuffer.read_all("normal") == normals).all(-1)
    assert same_surface.mean() > 0.99
    both = (pos[..., 3] > 0) & (rebuilt[..., 3] > 0)
    assert both.mean() > 0.3 and np.array_equal(pos[..., 3] > 0, rebuilt[..., 3] > 0)
    both &= same_surface
    rel = np.linalg.norm(rebuilt[..., :3] - pos[..., :3], axis=-1)[both] / pos[..., 3][both]
    assert rel.max() < 1e-4, rel.max()  # measured ~1e-6: interpolation order, not depth precision
    off = (np.abs(compact.image.astype(int) - plain.image) > 2).any(axis=-1)
    assert off.mean() < 0.01  # depth-test ties at tile seams and curtains may flip a few pixels


def test_reverse_z_float_depth_precision_10_m_to_400_km():
    """float32 GPU arithmetic simulated: relative distance error per decade stays below 2e-7."""
    from shaderkit.renderer.gpu.compact_gbuffer import reverse_z_projection

    proj = reverse_z_projection(60.0, 16 / 9, 1.0, 1e6).astype(np.float32)
    rng = np.random.default_rng(3)
    d = np.geomspace(10.0, 400000.0, 20000)
    xy = rng.uniform(-0.5, 0.5, (len(d), 2)) * d[:, None]
    view = np.column_stack([xy, -d, np.ones_like(d)]).astype(np.float32)
    clip = view @ proj.T
    depth = (clip[:, 2] / clip[:, 3]).astype(np.float32)
    back = np.float32(proj[2, 3]) / (depth + np.float32(proj[2, 2]))
    rel = np.abs(back.astype(np.float64) - d) / d
    assert rel.max() < 2e-7, rel.max()


@pytest.mark.slow
def test_raymarched_shadows_agree_with_the_ground_truth(gl_ok, embedded_pipeline, jacksboro):
    from shaderkit.renderer.reference import groundtruth as gt
    from shaderkit.renderer.scene.sun import light_direction  # noqa: F401  (the convention of LOW_SUN)

    camera = default_camera((192, 108))
    base = _settings(sun_light_dir=LOW_SUN)
    lit = embedded_pipeline.render(camera, base).image.astype(np.float64).sum(-1)
    pos = embedded_pipeline.targets.gbuffer.read_all("position").astype(np.float64)
    dark = embedded_pipeline.render(camera, base.replace(conf={"sun_light": (1.0, 1.0, 1.0, 0.0)})).image
    ray = embedded_pipeline.render(camera, base.replace(raymarch_shadows=True)).image.astype(np.float64).sum(-1)
    span = lit - dark.astype(np.float64).sum(-1)
    usable = (pos[..., 3] > 0) & (span > 30)
    shadowed = (lit - ray) > 0.5 * span
    world = pos[..., :3] + np.asarray(camera.position)
    lat, lon = (float(v) for v in camera.lat_lon_alt()[:2])
    hf = gt.Heightfield.from_dem(jacksboro, lat, lon, 40000.0)
    light = -np.asarray(LOW_SUN[:3])
    sun = (float(np.degrees(np.arctan2(light[0], light[1]))) % 360.0,
           float(np.degrees(np.arcsin(light[2] / np.linalg.norm(light)))))
    truth = gt.per_pixel(hf, world, None, usable, sun=sun).shadow
    agree = (shadowed[usable] == (truth[usable] > 0.5)).mean()
    assert usable.mean() > 0.2 and agree > 0.85, agree


NEW_VARIANTS = [
    ("ssao.frag", {"SSAO_METHOD": 1}), ("ssao.frag", {"SSAO_METHOD": 1, "SSAO_KERNEL_SIZE": 8}),
    ("ssao.frag", {"SSAO_SAMPLE_FALLOFF": 1}), ("ssao.frag", {"SSAO_RESOLUTION": 2, "POSITION_FROM_DEPTH": 1}),
    ("ssao.frag", {"SSAO_METHOD": 1, "POSITION_FROM_DEPTH": 1, "SSAO_KERNEL_SIZE": 64}),
    ("ssao_blur.frag", {"SSAO_BLUR_FIX": 1}), ("ssao_blur.frag", {"SSAO_BLUR_FIX": 1, "SSAO_BLUR_DIRECTION": 1}),
    ("ssao_upsample.frag", {}), ("ssao_upsample.frag", {"POSITION_FROM_DEPTH": 1}),
    ("ssao.frag", {"SSAO_SAMPLE_GUARD": 1}), ("ssao.frag", {"SSAO_SAMPLE_GUARD": 1, "SSAO_SAMPLE_FALLOFF": 1,
                                                            "POSITION_FROM_DEPTH": 1, "SSAO_RESOLUTION": 2}),
    ("ssao_blur.frag", {"SSAO_BLUR_SKY": 1}),
    ("ssao_blur.frag", {"SSAO_BLUR_SKY": 1, "SSAO_BLUR_FIX": 1, "SSAO_BLUR_DIRECTION": 1, "POSITION_FROM_DEPTH": 1}),
    ("compose.frag", {"CSM_ENABLED": 1, "CSM_FAR_FIX": 1}),
    ("compose.frag", {"SHADOW_RAYMARCH": 1, "SHADOW_RAY_STEPS": 32}),
    ("compose.frag", {"SHADOW_RAYMARCH": 1, "SHADOW_RAY_STEPS": 128, "POSITION_FROM_DEPTH": 1, "SSAO_ENABLED": 1}),
    ("compose.frag", {"POSITION_FROM_DEPTH": 1, "CSM_ENABLED": 1, "OVERLAY_MODE": 103, "OCTAHEDRAL_ENCODER": 1}),
]


def _units(target):
    pp = shaderkit.Preprocessor(include_dirs=[str(SHADERS)])
    out = []
    for stage, defines in NEW_VARIANTS:
        d = {k: str(v) for k, v in defines.items()}
        out.append((stage, defines, pp.preprocess(str(SHADERS / "screen_pass.vert"), target=target),
                    pp.preprocess(str(SHADERS / stage), defines=d, target=target)))
    return out


@pytest.mark.parametrize("target", ["gl330", "es300"])
def test_new_variants_link_on_mesa(gl_ok, target):
    failures = []
    for stage, defines, vu, fu in _units(target):
        try:
            gl_ok.program(vertex_shader=vu.text, fragment_shader=fu.text).release()
        except Exception as err:  # moderngl.Error
            failures.append(f"{stage} {defines}: {err}")
    assert not failures, "\n".join(failures)


def test_new_variants_validate_with_glslang(tmp_path):
    glslang = shutil.which("glslangValidator")
    if glslang is None:
        unavailable("glslangValidator not found (apt-get install glslang-tools)")
    files = []
    for target in ("gl330", "es300"):
        for k, (stage, _, _, fu) in enumerate(_units(target)):
            path = tmp_path / f"v{k:02d}_{target}_{stage}"
            path.write_text(fu.text)
            files.append(str(path))
    result = subprocess.run([glslang, *files], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout[-4000:]
