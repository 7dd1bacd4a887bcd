"""The compact G-buffer: positions reconstructed from a reverse-Z 32-bit float depth buffer.

    0  RGB8   albedo                                  clear 0
    1  RG16UI octahedral normal   (fragment output 2) clear 0
    2  R32UI  log distance        (fragment output 3) clear 0 = sky
    depth D32F, depth range [0, 1] (glClipControl ZERO_TO_ONE), reverse-Z: cleared to 0 = sky,
          test GREATER; view depth = proj[2][3] / (depth + proj[2][2]) (gbuffer_position.glsl)

15 bytes per pixel instead of 31: the RGBA32F position target (16 B) is gone.  tile.frag is
unchanged: its position output (location 1) goes to GL_NONE through glDrawBuffers, which
moderngl cannot express, so the draw buffers are set after every ``fbo.use()``.
Float depth has its finest steps near 0; reverse-Z puts the far terrain there, and with the
[0, 1] range no ``0.5 * z + 0.5`` rounds them away (the report's "not precise enough").

The projection has its far plane at infinity (proj[2][2] = 0, proj[2][3] = near): row 2 of
view_proj is near * (0, 0, 0, 1), so the vertex stage's clip z is ``near`` exactly (no rounded
multiply-add), the stored depth is near / w and the reconstruction near / depth; with near = 1
that is fl(1 / w) and fl(1 / depth), two correctly rounded operations: the depth round trip of
the vertex stage's w is <= 1.5 float32 units (8.4e-8 measured on llvmpipe,
tests/renderer/test_reverse_z_gpu.py).  The finite form (``far`` given) rounds twice more in
clip z = p22 * z + p23 and once in depth + p22 (2.1e-7); it is kept for comparison and the CPU
models (test_effects_hard_cases.py).  With the infinite far the GPU no longer clips at
``camera.far`` in this path: the CPU frustum culling (selection.py, the camera's finite
frustum) still drops tiles wholly beyond it, a tile straddling it is drawn whole.  Sky stays
depth 0 (w = infinity).
"""

from __future__ import annotations

import math

import numpy as np

from .gl_context import screen_texture
from .rawgl import DepthGL

GL_NONE = 0
GL_COLOR_ATTACHMENT0 = 0x8CE0
COMPACT_LAYOUT = (("albedo", 3, "f1"), ("normal", 2, "u2"), ("distance", 1, "u4"))
BYTES_PER_PIXEL = {"original": 3 + 16 + 4 + 4 + 4, "compact": 3 + 4 + 4 + 4}


def reverse_z_projection(fov_deg: float, aspect: float, near: float, far: float | None = None) -> np.ndarray:
    """Perspective with clip z in [0, w] (for ZERO_TO_ONE): depth 1 at ``near``, 0 at ``far``.

    ``far`` None or inf: the far plane at infinity, clip z = near, depth = near / w (the finite
    form's limit: near / (far - near) -> 0, far * near / (far - near) -> near)."""
    if not 0.0 < near < (math.inf if far is None else far):
        raise ValueError(f"need 0 < near < far, got near {near}, far {far}")
    f = 1.0 / np.tan(np.radians(fov_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    if far is None or math.isinf(far):
        m[2, 2], m[2, 3] = 0.0, near
    else:
        m[2, 2] = near / (far - near)
        m[2, 3] = far * near / (far - near)
    m[3, 2] = -1.0
    return m


def compact_projection(camera, far: float | None = None) -> np.ndarray:
    """The compact G-buffer's projection: reverse-Z, far plane at infinity unless ``far``."""
    return reverse_z_projection(camera.fov_deg, camera.aspect, camera.near, far)


def reverse_z_camera_config(camera, far: float | None = None) -> dict:
    """``camera.camera_config()`` with the reverse-Z projection (infinite far unless ``far``).

    The other passes keep working: SSAO uses view_proj's xy and w (row 3, unchanged), the
    atmosphere unprojects (x, y, 1, 1) through inv_proj (finite: the infinite projection is
    invertible, ndc z = 1 is the near plane, only the ray's direction is used), compose and the
    blurs read positions through gbuffer_position.glsl, CSM uses camera.view."""
    cfg = dict(camera.camera_config())
    proj = compact_projection(camera, far)
    view = np.asarray(cfg["view"], dtype=np.float64)
    view_proj = proj @ view
    cfg.update(proj=proj, view_proj=view_proj, inv_view_proj=np.linalg.inv(view_proj),
               inv_proj=np.linalg.inv(proj))
    return cfg


def reconstruct_positions(camera, depth: np.ndarray, far: float | None = None) -> np.ndarray:
    """(H, W, 4) float64 xyz + distance from a (H, W) depth read-back (top row first), as the
    shader does it; w = -1 where depth is 0 (sky).  For measuring the reconstruction error.
    ``far`` must be the one the depth was rendered with (``reverse_z_camera_config``)."""
    h, w = depth.shape
    proj = compact_projection(camera, far)
    d = depth.astype(np.float64)
    view_depth = np.where(d > 0, proj[2, 3] / np.maximum(d + proj[2, 2], 1e-30), 0.0)
    x = ((np.arange(w) + 0.5) / w * 2.0 - 1.0)[None, :]
    y = (1.0 - (np.arange(h) + 0.5) / h * 2.0)[:, None]
    view = np.stack([x / proj[0, 0] * view_depth, y / proj[1, 1] * view_depth, -view_depth + 0 * x], -1)
    pos = view @ camera.view_rotation()[:3, :3]  # R^T v per pixel
    out = np.concatenate([pos, np.linalg.norm(pos, axis=-1, keepdims=True)], -1)
    out[d <= 0] = (0.0, 0.0, 0.0, -1.0)
    return out


class CompactGBuffer:
    """Same interface as ``GBuffer`` for the passes (``fbo``, ``clear``, ``[name]``)."""

    compact = True
    # fragment outputs 0..3 (albedo, position, normal, distance) -> attachments
    DRAW_BUFFERS = (GL_COLOR_ATTACHMENT0, GL_NONE, GL_COLOR_ATTACHMENT0 + 1, GL_COLOR_ATTACHMENT0 + 2)

    def __init__(self, ctx, gl, size):
        self.ctx, self.gl, self.size = ctx, gl, tuple(size)
        self.depth_gl = DepthGL()
        self.textures = {name: screen_texture(ctx.texture(self.size, comps, dtype=dtype))
                         for name, comps, dtype in COMPACT_LAYOUT}
        self.depth = screen_texture(gl.depth32f_texture(self.size))
        self.fbo = ctx.framebuffer([self.textures[n] for n, _, _ in COMPACT_LAYOUT], self.depth)

    def __getitem__(self, name: str):
        return self.depth if name == "depth" else self.textures[name]

    def use(self) -> None:
        self.fbo.use()
        self.depth_gl.draw_buffers(self.DRAW_BUFFERS)

    def clear(self) -> None:
        self.use()
        self.fbo.clear(0.0, 0.0, 0.0, 0.0, depth=0.0)  # reverse-Z: 0 is the far plane
        self.depth_gl.clear_uint(2)
        self.depth_gl.clear_uint(3)

    def read_depth(self) -> np.ndarray:
        """(H, W) float32 depth, top row first."""
        data = self.fbo.read(attachment=-1, components=1, dtype="f4")
        return np.frombuffer(data, np.float32).reshape(self.size[1], self.size[0])[::-1].copy()

    def read_all(self, name: str) -> np.ndarray:
        """(H, W, comps) of a colour attachment, top row first (as ``GBuffer.read_all``)."""
        index = [n for n, _, _ in COMPACT_LAYOUT].index(name)
        _, comps, dtype = COMPACT_LAYOUT[index]
        data = self.fbo.read(components=comps, attachment=index, dtype=dtype)
        h, w = self.size[1], self.size[0]
        return np.frombuffer(data, dtype=np.dtype(dtype.replace("f1", "u1"))).reshape(h, w, comps)[::-1].copy()

    def read_distance_code(self, x: int, y: int) -> int:
        gl_y = self.size[1] - y - 1
        data = self.fbo.read(viewport=(x, gl_y, 1, 1), components=1, attachment=2, dtype="u4")
        return int(np.frombuffer(data, np.uint32)[0])

    def release(self) -> None:
        self.fbo.release()
        for texture in self.textures.values():
            texture.release()
        self.depth.release()
