"""Reverse-Z depth precision in the GPU's own float32 arithmetic (Mesa llvmpipe here and in CI).

The CPU models in test_effects_hard_cases.py simulate float32; these tests draw through the real
GL state of the compact G-buffer's geometry pass (renderer/pipeline.py ``_geometry``):
glClipControl(LOWER_LEFT, ZERO_TO_ONE) through ``DepthGL``, the reverse-Z projection from
``reverse_z_camera_config`` in the camera_config UBO (far plane at infinity, as the renderer uses
it; the former finite far measured beside it), a D32F depth texture cleared to 0, test
GREATER, and clip = camera.view_proj * vec4(camera-relative position, 1) as tile.vert computes it.
The reconstruction runs the shipped shaders/gbuffer_position.glsl (POSITION_FROM_DEPTH 1),
flattened by shaderkit's preprocessor, behind the shipped screen_pass.vert.

Points (size 1) rather than triangles: a point's depth is its vertex's z / w, constant over the
pixel, so what is measured is the projection, the divide, the D32F store and the reconstruction,
not the rasteriser's plane interpolation (which the terrain test in test_ssao_shadows.py covers).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from .pipeline_support import gl_ok  # noqa: F401

SHADERS = Path(__file__).resolve().parents[2] / "shaders"
ORDER_SIZE = (640, 640)      # 409,600 pixels: one per pair
RECON_SIZE = (640, 360)      # 230,400 depths, 16:9 as the renderer's default viewport
PAIRS = 400_000
APART = 1.0001               # 0.01 % apart along the same ray

# Test-only probe: the vertex stage computes clip exactly as tile.vert does; PIXEL_OVERRIDE moves
# the point to a chosen pixel without touching clip.z / clip.w (so z / w, the depth, is the one
# the real position gets).  The fragment writes the vertex stage's clip z, w and the point's id.
PROBE_VERT = """\
#include "precision.glsl"
#include "ubo/camera_config.glsl"
in highp vec3 in_position;   // camera-relative, float32
in highp vec2 in_pixel;      // NDC of the pixel centre (PIXEL_OVERRIDE 1)
in highp float in_id;
flat out highp vec4 probe;
void main() {
    highp vec4 clip = camera.view_proj * vec4(in_position, 1.0);
#if PIXEL_OVERRIDE
    gl_Position = vec4(in_pixel * clip.w, clip.z, clip.w);
#else
    gl_Position = clip;
#endif
    probe = vec4(clip.z, clip.w, in_id, 1.0);
}
"""
PROBE_FRAG = """\
#include "precision.glsl"
flat in highp vec4 probe;
layout(location = 0) out highp vec4 out_probe;
void main() { out_probe = probe; }
"""
# The reconstruction: the shipped function, nothing else.
RECON_FRAG = """\
#include "precision.glsl"
#include "gbuffer_position.glsl"
in highp vec2 texcoords;
layout(location = 0) out highp vec4 out_position;
void main() { out_position = gbuffer_position(texcoords); }
"""


# -- programs and GL state ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def programs(gl_context, tmp_path_factory):
    import shaderkit

    root = tmp_path_factory.mktemp("reverse_z_probe")
    for name, text in (("probe.vert", PROBE_VERT), ("probe.frag", PROBE_FRAG), ("recon.frag", RECON_FRAG)):
        (root / name).write_text(text)
    pp = shaderkit.Preprocessor(include_dirs=[str(SHADERS)])

    def link(vert, frag, **defines):
        d = {k: str(v) for k, v in defines.items()}
        vu = pp.preprocess(str(vert), defines=d, target="gl330")
        fu = pp.preprocess(str(frag), defines=d, target="gl330")
        prog = gl_context.program(vertex_shader=vu.text, fragment_shader=fu.text)
        prog["camera_config"].binding = 1  # CAMERA_CONFIG.binding (330 cannot declare it)
        return prog, fu

    point, _ = link(root / "probe.vert", root / "probe.frag", PIXEL_OVERRIDE=0)
    pair, _ = link(root / "probe.vert", root / "probe.frag", PIXEL_OVERRIDE=1)
    recon, recon_unit = link(SHADERS / "screen_pass.vert", root / "recon.frag", POSITION_FROM_DEPTH=1)
    # the flattened text is the shipped function's: the formula this file measures
    assert "camera.proj[3][2] / (depth + camera.proj[2][2])" in recon_unit.text
    progs = {"point": point, "pair": pair, "recon": recon}
    yield progs
    for p in progs.values():
        p.release()


class Target:
    """RGBA32F colour + D32F depth of one size (a moderngl depth texture re-specified as 32F)."""

    def __init__(self, ctx, size):
        from shaderkit.renderer.gpu.gl_context import screen_texture
        from shaderkit.renderer.gpu.gl_context import RawGL

        self.ctx, self.size = ctx, size
        self.gl = RawGL(ctx)
        self.colour = screen_texture(ctx.texture(size, 4, dtype="f4"))
        self.depth = screen_texture(self.gl.depth32f_texture(size))
        assert self.gl.texture_format(self.depth).internal_format == "DEPTH_COMPONENT32F"
        self.fbo = ctx.framebuffer([self.colour], self.depth)

    def read_colour(self) -> np.ndarray:
        """(H, W, 4) float32, GL row order (row 0 = bottom)."""
        w, h = self.size
        return np.frombuffer(self.fbo.read(components=4, dtype="f4"), np.float32).reshape(h, w, 4).copy()

    def read_depth(self) -> np.ndarray:
        w, h = self.size
        return np.frombuffer(self.fbo.read(attachment=-1, components=1, dtype="f4"), np.float32).reshape(h, w).copy()

    def release(self) -> None:
        from shaderkit.renderer.gpu.gl_context import park_framebuffer

        park_framebuffer(self.ctx)
        self.fbo.release()
        self.colour.release()
        self.depth.release()


def _camera_ubo(ctx, cfg):
    from shaderkit.renderer.scene.ubo_blocks import CAMERA_CONFIG

    ubo = ctx.buffer(CAMERA_CONFIG.pack(cfg))
    ubo.bind_to_uniform_block(CAMERA_CONFIG.binding)
    return ubo


def _draw_points(ctx, prog, target, cfg, position, pixel, ids, *, reverse: bool, clip_control: bool = True):
    """One draw call of POINTS into ``target`` in the geometry pass's depth state."""
    import moderngl

    from shaderkit.renderer.gpu.compact_gbuffer import DepthGL

    data = np.zeros((len(position), 6), np.float32)
    data[:, 0:3], data[:, 3:5], data[:, 5] = position, pixel, ids
    vbo = ctx.buffer(data.tobytes())
    ubo = _camera_ubo(ctx, cfg)
    if "in_pixel" in prog:
        content = (vbo, "3f 2f 1f", "in_position", "in_pixel", "in_id")
    else:  # PIXEL_OVERRIDE 0: in_pixel is not an active attribute
        content = (vbo, "3f 8x 1f", "in_position", "in_id")
    vao = ctx.vertex_array(prog, [content])
    depth_gl = DepthGL()
    try:
        target.fbo.use()
        ctx.viewport = (0, 0, *target.size)
        target.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=0.0 if reverse else 1.0)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = ">" if reverse else "<"
        ctx.point_size = 1.0
        if clip_control:
            with depth_gl.zero_to_one():
                vao.render(moderngl.POINTS)
        else:
            vao.render(moderngl.POINTS)
        ctx.finish()
    finally:
        ctx.depth_func = "<"
        ctx.disable(moderngl.DEPTH_TEST)
        vao.release()
        vbo.release()
        ubo.release()


def _pixel_ndc(size):
    """(W*H, 2) float64 NDC of the pixel centres, GL order (row 0 = bottom), row-major."""
    w, h = size
    x = (np.arange(w) + 0.5) / w * 2.0 - 1.0
    y = (np.arange(h) + 0.5) / h * 2.0 - 1.0
    return np.stack(np.broadcast_arrays(x[None, :], y[:, None]), -1).reshape(-1, 2)


def _camera(kind: str, size, near: float):
    from shaderkit.renderer.scene.camera import Camera

    if kind == "down":  # looking straight down: the view rotation is the identity
        return Camera((0.0, 0.0, 5000.0), (0.0, 0.0, 0.0), size, 60.0, near=near, far=1e6)
    # a tilted, rotated camera: every matrix entry of view_proj is in play
    return Camera((1000.0, -2000.0, 3000.0), (21000.0, 35000.0, 0.0), size, 60.0, near=near, far=1e6)


# -- 1. reconstruction --------------------------------------------------------------------------
U = 2.0 ** -24   # float32 unit roundoff: one correctly rounded operation is off by <= U relative
# Measured on Mesa 22.3.6 llvmpipe, LLVM 15 (float32 probes of every stage, bit for bit):
#   vertex stage  clip.z = fl(fl(p22 * z) + p23), no FMA; w = the 3-term float32 dot product of
#                 view_proj's row 3 (-back, rounded to float32) with the float32 position
#   divide        fl(clip.z * fl(1 / clip.w)) (reciprocal, then multiply)
#   reconstruction  gbuffer_position.glsl's fl(p23 / fl(depth + p22)) is correctly rounded
# The renderer's projection has its far plane at infinity (p22 = 0, p23 = near): clip.z = near
# exactly, and with near = 1 the depth is fl(1 / w) (the multiply by 1 is exact) and the shader's
# view depth fl(1 / depth): two correctly rounded reciprocals, <= 1.5 U of the vertex stage's w
# (U (m / 2 + 1 / m) for w's significand m in [1, 2)).  Straight down w = -z exactly, so that is
# the end-to-end error: the 1e-7 holds.  Near 0.1 adds fl(0.1 * ...) in the divide; a
# rotated camera's w is itself a float32 dot product of float32 matrix entries, off the exact
# view depth before any depth encoding (the original's RGBA32F target stores the position and
# has no w).  The finite far (p22 = near / (far - near)) is measured beside it for comparison.
SHADER_BOUND = 1e-7          # the bound; 2 correctly rounded ops: <= 2 U = 1.19e-7
INFINITE = None
FINITE = 1e6                 # the camera's far, the former projection
BUDGET = {  # (kind, near, far): (end to end view depth, end to end xyz) in U; measured max beside
    ("down", 1.0, INFINITE): (1.5, 3.5),     # 1.41 U (8.42e-8), xyz 3.22 U (1.92e-7)
    ("down", 0.1, INFINITE): (2.2, 4.0),     # 1.99 U (1.19e-7), xyz 3.52 U (2.10e-7)
    ("tilted", 1.0, INFINITE): (5.5, 5.5),   # 5.05 U (3.01e-7), xyz 4.75 U (2.83e-7)
    ("tilted", 0.1, INFINITE): (6.0, 6.0),   # 5.65 U (3.37e-7), xyz 5.52 U (3.29e-7)
    ("down", 1.0, FINITE): (4.0, 5.5),       # 3.45 U (2.06e-7), xyz 4.8 U (2.87e-7)
    ("tilted", 1.0, FINITE): (7.0, 7.0),     # 5.93 U (3.53e-7), xyz 5.6 U (3.36e-7)
}
# the depth buffer's round trip of the vertex stage's own w (store + gbuffer_position.glsl's view
# depth, against w as the vertex stage computed it), in U: what the depth encoding costs
ROUND_TRIP = {
    ("down", 1.0, INFINITE): 1.5, ("tilted", 1.0, INFINITE): 1.5,  # 1.41 U, 1.41 U
    ("down", 0.1, INFINITE): 2.2, ("tilted", 0.1, INFINITE): 2.2,  # 1.99 U, 1.99 U (fl(0.1 * ..))
    ("down", 1.0, FINITE): 4.0, ("tilted", 1.0, FINITE): 4.0,      # 3.45 U, 3.47 U
}
RECON_CASES = [
    pytest.param(("down", 1.0, INFINITE), id="renderer-near-1-straight-down"),
    pytest.param(("down", 0.1, INFINITE), id="near-0.1-straight-down"),
    pytest.param(("tilted", 1.0, INFINITE), id="renderer-near-1-tilted"),
    pytest.param(("tilted", 0.1, INFINITE), id="near-0.1-tilted"),
    pytest.param(("down", 1.0, FINITE), id="finite-far-near-1-straight-down"),
    pytest.param(("tilted", 1.0, FINITE), id="finite-far-near-1-tilted"),
]


def _reconstruct(ctx, prog, depth_texture, cfg, size) -> np.ndarray:
    """gbuffer_position.glsl over every texel of ``depth_texture`` with ``cfg`` in the UBO:
    (W*H, 4) float64, GL row order."""
    ubo, out = _camera_ubo(ctx, cfg), Target(ctx, size)
    try:
        depth_texture.use(10)
        prog["texin_depth"].value = 10
        vao = ctx.vertex_array(prog, [])
        out.fbo.use()
        ctx.viewport = (0, 0, *size)
        out.fbo.clear(0.0, 0.0, 0.0, 0.0)
        vao.render(vertices=3)
        vao.release()
        rebuilt = out.read_colour().reshape(-1, 4).astype(np.float64)
        assert ctx.error == "GL_NO_ERROR"
    finally:
        ubo.release()
        out.release()
    return rebuilt


@pytest.fixture(scope="module", params=RECON_CASES)
def recon(request, gl_context, programs):
    """Draw 230,400 points at view depths 10 m .. 400 km (geometric, one per pixel, shuffled over
    the screen) in the geometry pass's state, reconstruct with gbuffer_position.glsl, measure."""
    from shaderkit.renderer.gpu.compact_gbuffer import reconstruct_positions, reverse_z_camera_config

    kind, near, far = request.param
    ctx = gl_context
    camera = _camera(kind, RECON_SIZE, near)
    cfg = reverse_z_camera_config(camera, far)
    proj32 = np.asarray(cfg["proj"], np.float32)          # what the UBO holds
    p00, p11, p22, p23 = (np.float64(proj32[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (2, 3)))
    if far is INFINITE:
        assert (p22, p23) == (0.0, np.float64(np.float32(near)))
        assert np.isfinite(cfg["inv_proj"]).all() and np.isfinite(cfg["inv_view_proj"]).all()
    axes = camera.axes                                    # rows: right, up, back
    inv_view32 = np.asarray(cfg["inv_view"], np.float32).astype(np.float64)[:3, :3]

    n = RECON_SIZE[0] * RECON_SIZE[1]
    rng = np.random.default_rng(5)
    d_want = np.geomspace(10.0, 400000.0, n)[rng.permutation(n)]    # view depth per pixel
    ndc = _pixel_ndc(RECON_SIZE)
    view = np.column_stack([ndc[:, 0] / p00 * d_want, ndc[:, 1] / p11 * d_want, -d_want])
    position = (view @ axes).astype(np.float32)           # camera-relative float32: the input
    pos_true = position.astype(np.float64)
    d_true = -(pos_true @ axes.T)[:, 2]                   # exact view depth of that input

    target = Target(ctx, RECON_SIZE)
    try:
        ids = np.arange(n, dtype=np.float32)
        _draw_points(ctx, programs["point"], target, cfg, position, ndc.astype(np.float32), ids, reverse=True)
        probe = target.read_colour().reshape(n, 4)
        depth32 = target.read_depth()
        assert np.array_equal(probe[:, 2], ids), "a point missed its pixel"
        rebuilt = _reconstruct(ctx, programs["recon"], target.depth, cfg, RECON_SIZE)
        # the same depth buffer through the same shader with inv_view = identity: -pos.z is then
        # gbuffer_position.glsl's own float32 view depth, whatever the camera's rotation
        unrotated = _reconstruct(ctx, programs["recon"], target.depth, dict(cfg, inv_view=np.eye(4)), RECON_SIZE)
    finally:
        target.release()
    assert (rebuilt[:, 3] > 0).all(), "sky where a point was drawn"

    depth = depth32.reshape(n).astype(np.float64)
    z32, w32 = probe[:, 0], probe[:, 1]                   # the vertex stage's clip z and w
    w64 = w32.astype(np.float64)
    depth_exact = p23 / d_true - p22                      # z / w of the input, UBO constants, exact
    # float64 gbuffer_position() of the stored depth, with the UBO's float32 constants
    d64 = p23 / (depth + p22)
    view64 = np.column_stack([ndc[:, 0] / p00, ndc[:, 1] / p11, -np.ones(n)]) * d64[:, None]
    pos64 = view64 @ inv_view32.T
    pos_gpu = rebuilt[:, :3]
    d_gpu = -(pos_gpu @ axes.T)[:, 2]
    d_shader = -unrotated[:, 2]                           # the shader's float32 view depth
    signed = (d_gpu - d_true) / d_true
    cpu = reconstruct_positions(camera, depth32[::-1], far).reshape(n, 4)  # the CPU mirror, top row first
    cpu = cpu.reshape(RECON_SIZE[1], RECON_SIZE[0], 4)[::-1].reshape(n, 4)
    dist = np.linalg.norm(pos_true, axis=-1)
    m = {
        "case": request.param, "kind": kind, "d_true": d_true,
        # the vertex stage (input side): the stored depth vs exact, and what it costs in view depth
        "depth_ulp": np.abs(depth - depth_exact) / np.spacing(depth32.reshape(n)).astype(np.float64),
        "input": np.abs(d64 - d_true) / d_true,
        # w as the vertex stage computed it vs the exact view depth: no depth encoding involved
        "w_vertex": np.abs(w64 - d_true) / d_true,
        # ... of which the float32 rounding of view_proj's row 3 (-back), the dot product exact
        "w_matrix": np.abs(pos_true @ np.asarray(cfg["view_proj"], np.float32)[3, :3].astype(np.float64)
                           - d_true) / d_true,
        # the depth buffer's round trip of that w: store, then gbuffer_position.glsl's view depth
        "round_trip": np.abs(d_shader - w64) / w64,
        # gbuffer_position.glsl alone, on the stored depth
        "shader_depth": np.abs(d_shader - d64) / d64,
        "shader_xyz": np.linalg.norm(pos_gpu - pos64, axis=-1) / np.linalg.norm(pos64, axis=-1),
        # end to end vs the float64 truth of the float32 input
        "end": np.abs(signed), "mean": float(signed.mean()),
        "end_xyz": np.linalg.norm(pos_gpu - pos_true, axis=-1) / dist,
        "cpu_mirror": np.linalg.norm(cpu[:, :3] - pos_gpu, axis=-1) / dist,
    }
    # which float32 model the driver follows (printed, not asserted: it is the driver's business)
    stored = depth32.reshape(n)
    div_once = float(np.mean(stored == z32 / w32))
    div_rcp = float(np.mean(stored == z32 * (np.float32(1.0) / w32)))
    shader_model = float(np.mean(d_shader.astype(np.float32) == np.float32(p23) / (stored + np.float32(p22))))
    decades = np.floor(np.log10(d_true)).astype(int)
    per_decade = ", ".join(f"1e{k}: {m['end'][decades == k].max():.3g}" for k in np.unique(decades))
    print(f"\n[{kind} near={near} far={'inf' if far is None else f'{far:g}'}] clip.z == p23 "
          f"{float(np.mean(z32 == np.float32(p23))):.1%}; w vs exact view depth {m['w_vertex'].max():.3g} "
          f"({m['w_vertex'].max() / U:.2f} U; float32 matrix entries alone {m['w_matrix'].max():.3g}); "
          f"stored depth vs exact z/w: {m['depth_ulp'].max():.2f} ulp -> view depth {m['input'].max():.3g}; "
          f"depth round trip of w {m['round_trip'].max():.3g} "
          f"({m['round_trip'].max() / U:.2f} U); gbuffer_position.glsl: view depth "
          f"{m['shader_depth'].max():.3g}, xyz {m['shader_xyz'].max():.3g}; end to end: view depth max "
          f"{m['end'].max():.3g} ({m['end'].max() / U:.2f} U), p99.9 {np.quantile(m['end'], 0.999):.3g}, "
          f"mean {m['mean']:+.2g}; xyz {m['end_xyz'].max():.3g} ({m['end_xyz'].max() / U:.2f} U); CPU mirror "
          f"vs GPU {m['cpu_mirror'].max():.3g}; per decade {per_decade}; stored depth == fl(z / w) "
          f"{div_once:.1%}, == fl(z * fl(1 / w)) {div_rcp:.1%}; shader view depth == "
          f"fl(p23 / fl(depth + p22)) {shader_model:.1%}")
    return m


def test_gpu_reverse_z_reconstruction_10_m_to_400_km(gl_ok, recon):
    m = recon
    assert m["d_true"].min() < 10.001 and m["d_true"].max() > 399990.0
    # gbuffer_position.glsl's view depth of the stored depth (inv_view = identity pass): the
    # issue's bound holds for the reconstruction step (measured 4.2e-8 near 1 / 5.9e-8 near 0.1 with
    # the infinite far: one divide; 8.9e-8 with the finite far: add + divide)
    assert m["shader_depth"].max() <= SHADER_BOUND, m["shader_depth"].max()
    if m["kind"] == "down":
        # no systematic scale: a p22 / p23 mismatch between projection and reconstruction would
        # show here (with a rotated camera the matrices' own float32 entries bias it by ~0.6 U)
        assert abs(m["mean"]) < 1e-8, m["mean"]
    # the depth encoding's own cost: store + reconstruct of the vertex stage's w
    assert m["round_trip"].max() <= ROUND_TRIP[m["case"]] * U, (m["round_trip"].max(), m["round_trip"].max() / U)
    # xyz adds the float32 texel-centre NDC, / proj[0][0], * view depth and the 3-term rotation
    # mat3(inv_view) * view: measured <= 2.6 U straight down, 3.6 U rotated
    assert m["shader_xyz"].max() <= 4.5 * U, (m["shader_xyz"].max(), m["shader_xyz"].max() / U)
    depth_u, xyz_u = BUDGET[m["case"]]
    assert m["end"].max() <= depth_u * U, (m["end"].max(), m["end"].max() / U)
    assert m["end_xyz"].max() <= xyz_u * U, (m["end_xyz"].max(), m["end_xyz"].max() / U)
    # gpu.compact_gbuffer.reconstruct_positions (float64) agrees with the shader
    assert m["cpu_mirror"].max() <= xyz_u * U, m["cpu_mirror"].max()


ROUND_TRIP_XFAIL = {
    ("down", 0.1, INFINITE): "near 0.1: fl(0.1 * fl(1 / w)) rounds once more than near 1: 1.19e-7",
    ("tilted", 0.1, INFINITE): "near 0.1: fl(0.1 * fl(1 / w)) rounds once more than near 1: 1.19e-7",
    ("down", 1.0, FINITE): "the finite far's clip.z = fl(fl(p22 * z) + p23) and fl(depth + p22): 2.06e-7",
    ("tilted", 1.0, FINITE): "the finite far's clip.z = fl(fl(p22 * z) + p23) and fl(depth + p22): 2.07e-7",
}


def _expect(request, recon, xfails):
    reason = xfails.get(recon["case"])
    if reason is not None:
        request.applymarker(pytest.mark.xfail(strict=True, reason="OPEN: " + reason))
    return recon


def test_gpu_reverse_z_depth_round_trip_meets_1e_7(gl_ok, request, recon):
    """The part of the error that is the depth encoding's: the vertex stage's float32 w, stored
    as fl(near * fl(1 / w)) and read back by gbuffer_position.glsl, against that same w.  With the
    renderer's near 1 m and the infinite far: two reciprocals, <= 1.5 U = 8.94e-8 (measured 8.42e-8
    for both cameras, 16 % under 1e-7)."""
    m = _expect(request, recon, ROUND_TRIP_XFAIL)
    assert m["round_trip"].max() <= 1e-7, m["round_trip"].max()


_NOT_DEPTH = ("the rotated camera's w, the vertex stage's 3-term float32 dot product of view_proj's "
              "float32 row 3 with the float32 position (tile.vert's), is itself up to 1.83e-7 (3.07 U) "
              "off the exact view depth before any depth encoding (2.5e-8 of it the matrix entries' "
              "float32 rounding, the rest the unfused multiplies and adds); the depth round trip of "
              "that w adds 8.41e-8 (1.41 U, near 1; 1.19e-7 near 0.1) and the rotation "
              "back, mat3(inv_view) * view in float32, the rest: 3.01e-7 (near 1) .. 3.37e-7 (near "
              "0.1) end to end")
END_TO_END_XFAIL = {
    ("down", 0.1, INFINITE): (
        "near 0.1 is not a power of two: llvmpipe stores fl(0.1 * fl(1 / w)) and the shader "
        "divides fl(0.1 / depth), three roundings where near 1 has two: 1.19e-7 (1.99 U), 2 % over "
        "(this part is the depth encoding's; the renderer's near is 1 m)"),
    ("tilted", 1.0, INFINITE): "not the depth encoding: " + _NOT_DEPTH,
    ("tilted", 0.1, INFINITE): "not the depth encoding alone: " + _NOT_DEPTH,
    ("down", 1.0, FINITE): (
        "the finite far (the former projection): clip.z = fl(fl(p22 * z) + p23) and the shader's "
        "fl(depth + p22) round twice more: 2.06e-7 (3.45 U)"),
    ("tilted", 1.0, FINITE): "the finite far: 3.53e-7, its clip.z roundings (round trip 2.07e-7) on top "
                             "of " + _NOT_DEPTH,
}


def test_gpu_reverse_z_end_to_end_meets_1e_7(gl_ok, request, recon):
    """The issue's 1e-7 on the view depth, end to end (float32 input -> GPU -> float64 truth).
    Holds for the renderer's projection with the camera straight down (w = -z exactly):
    measured 8.42e-8 (1.41 U, bound 1.5 U), 16 % margin; the strict xfails say why elsewhere.
    The full xyz vector is not held to 1e-7 (budgets in U above: 1.92e-7 straight down): its
    lateral part is the float32 texel-centre NDC arithmetic, and the float32 input itself lies
    up to ~0.5 ulp off the pixel centre's ray, which the depth buffer cannot represent."""
    m = _expect(request, recon, END_TO_END_XFAIL)
    assert m["end"].max() <= 1e-7, m["end"].max()


# -- 2. ordering ----------------------------------------------------------------------------------
def _pairs(camera, rng):
    """(near, far) camera-relative float32 positions: random directions in the view frustum,
    distances log-uniform in 10 m .. 100 km, far = 1.0001 x near along the same ray."""
    from shaderkit.renderer.gpu.compact_gbuffer import reverse_z_projection

    proj = reverse_z_projection(camera.fov_deg, camera.aspect, camera.near, camera.far)
    dist = np.exp(rng.uniform(math.log(10.0), math.log(100000.0), PAIRS))
    ndc = rng.uniform(-0.98, 0.98, (PAIRS, 2))
    ray = np.column_stack([ndc[:, 0] / proj[0, 0], ndc[:, 1] / proj[1, 1], -np.ones(PAIRS)])
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    direction = ray @ camera.axes                          # view -> camera-relative world
    near_pt = (direction * dist[:, None]).astype(np.float32)
    far_pt = (direction * (dist * APART)[:, None]).astype(np.float32)
    return near_pt, far_pt, dist


ORDER_CASES = {
    # name: (reverse-Z projection, glClipControl ZERO_TO_ONE, reverse-Z far)
    "reverse-z": (True, True, INFINITE),        # the compact G-buffer
    "reverse-z-finite-far": (True, True, FINITE),  # the former projection
    "original": (False, False, None),           # glm::perspective, [-1, 1], D32F cleared to 1, LESS
    "reverse-z-without-clip-control": (True, False, INFINITE),  # depth = 0.5 z + 0.5: what ZERO_TO_ONE avoids
}


def _misordered(ctx, prog, camera, near_pt, far_pt, case):
    from shaderkit.renderer.gpu.compact_gbuffer import reverse_z_camera_config

    reverse, clip_control, far = ORDER_CASES[case]
    cfg = reverse_z_camera_config(camera, far) if reverse else camera.camera_config()
    pixel = _pixel_ndc(ORDER_SIZE)[:PAIRS].astype(np.float32)
    near_id = (np.arange(PAIRS) * 2 + 1).astype(np.float32)    # 2 i + 1 near, 2 i + 2 far
    far_id = near_id + 1
    target = Target(ctx, ORDER_SIZE)
    bad = {}
    try:
        # near first: a strictly inverted pair lets the far point through (equal depths do not);
        # far first: the near point must pass strictly, so ties show as well.
        for order, first, second in (("near first", (near_pt, near_id), (far_pt, far_id)),
                                     ("far first", (far_pt, far_id), (near_pt, near_id))):
            _draw_points(ctx, prog, target, cfg, np.concatenate([first[0], second[0]]),
                         np.concatenate([pixel, pixel]), np.concatenate([first[1], second[1]]),
                         reverse=reverse, clip_control=clip_control)
            survivor = target.read_colour().reshape(-1, 4)[:, 2]
            assert (survivor[PAIRS:] == 0).all(), "a point landed outside the pairs' pixels"
            survivor = survivor[:PAIRS]
            assert ((survivor == near_id) | (survivor == far_id)).all(), "a pair missed its pixel"
            bad[order] = survivor != near_id
    finally:
        target.release()
    return bad


@pytest.fixture(scope="module")
def order_scene():
    camera = _camera("tilted", ORDER_SIZE, 1.0)   # the renderer's near 1 m (camera.far 1000 km)
    return (camera, *_pairs(camera, np.random.default_rng(11)))


@pytest.mark.parametrize("case", list(ORDER_CASES))
def test_gpu_orders_400k_pairs_0_01_percent_apart(gl_ok, programs, order_scene, case):
    """Pair i's two points land on pixel i (PIXEL_OVERRIDE: xy only; z and w are the real
    projection of the camera-relative float32 position), each with its own id; the survivor of
    the depth test must be the nearer point, in both drawing orders (the second catches ties)."""
    camera, near_pt, far_pt, dist = order_scene
    bad = _misordered(gl_ok, programs["pair"], camera, near_pt, far_pt, case)
    inverted = int(bad["near first"].sum())
    wrong = bad["near first"] | bad["far first"]           # inverted or tied
    ties = int((bad["far first"] & ~bad["near first"]).sum())
    first = float(dist[wrong].min()) if wrong.any() else None
    print(f"\n[{case}] {PAIRS} pairs 0.01 % apart, 10 m .. 100 km: {int(wrong.sum())} mis-ordered "
          f"({inverted} inverted, {ties} tied); nearest mis-ordered pair at "
          f"{'-' if first is None else f'{first:.0f} m'}")
    if case in ("reverse-z", "reverse-z-finite-far"):
        assert int(wrong.sum()) == 0, (inverted, ties, first)
    else:  # the same test fails the original: it can fail
        assert wrong.sum() > PAIRS // 100, (case, int(wrong.sum()))
