"""Render targets: the original's G-buffer, the 1 x H sky, the output, SSAO and shadow maps.

G-buffer (REFERENCE.md section 3), cleared every frame:

    0  RGB8     albedo (overlays 1-5 mixed in)          clear 0
    1  RGBA32F  camera-relative xyz, w = distance       clear (0, 0, 0, -1): w < 0 is sky
    2  RG16UI   octahedral normal                       clear 0
    3  R32UI    log distance for read-back (picking)    clear 0 = sky (scene.picking)
    depth D32F  (re-specified from moderngl's 24-bit depth texture)

Targets are made for one viewport and only for what the scene enables (no SSAO or shadow
textures unless asked); ``ensure_*`` rebuilds them when the size changes.
"""

from __future__ import annotations

import numpy as np

from .gl_context import RawGL, park_framebuffer, screen_texture

GBUFFER_LAYOUT = (
    ("albedo", 3, "f1"),
    ("position", 4, "f4"),
    ("normal", 2, "u2"),
    ("distance", 1, "u4"),
)
EXPECTED_FORMATS = {"albedo": "RGB8", "position": "RGBA32F", "normal": "RG16UI",
                    "distance": "R32UI", "depth": "DEPTH_COMPONENT32F"}


class GBuffer:
    compact = False

    def __init__(self, ctx, gl: RawGL, size: tuple[int, int]):
        self.ctx, self.gl, self.size = ctx, gl, tuple(size)
        self.textures = {name: screen_texture(ctx.texture(self.size, comps, dtype=dtype))
                         for name, comps, dtype in GBUFFER_LAYOUT}
        self.depth = gl.depth32f_texture(self.size)
        self.fbo = ctx.framebuffer([self.textures[n] for n, _, _ in GBUFFER_LAYOUT], self.depth)

    def __getitem__(self, name: str):
        return self.depth if name == "depth" else self.textures[name]

    def use(self) -> None:
        self.fbo.use()

    def clear(self) -> None:
        self.fbo.use()
        # float attachments: one clear colour with w = -1 (albedo clamps it to 0)
        self.fbo.clear(0.0, 0.0, 0.0, -1.0, depth=1.0)
        self.gl.clear_uint(self.fbo, 2)
        self.gl.clear_uint(self.fbo, 3)

    def formats(self) -> dict[str, object]:
        """What the driver made of every attachment (internal format, bits, types)."""
        return {name: self.gl.texture_format(self[name]) for name in EXPECTED_FORMATS}

    def _read(self, name: str, dtype, comps: int, x: int, y: int, w: int = 1, h: int = 1) -> np.ndarray:
        """Pixels of an attachment; (x, y) from the top-left, like image coordinates."""
        gl_y = self.size[1] - y - h
        index = [n for n, _, _ in GBUFFER_LAYOUT].index(name)
        data = self.fbo.read(viewport=(x, gl_y, w, h), components=comps, attachment=index, dtype=dtype)
        return np.frombuffer(data, dtype=np.dtype(dtype.replace("f1", "u1"))).reshape(h, w, comps)[::-1]

    def read_distance_code(self, x: int, y: int) -> int:
        return int(self._read("distance", "u4", 1, x, y)[0, 0, 0])

    def read_position(self, x: int, y: int) -> np.ndarray:
        return self._read("position", "f4", 4, x, y)[0, 0]

    def read_all(self, name: str) -> np.ndarray:
        comps = {n: c for n, c, _ in GBUFFER_LAYOUT}[name]
        dtype = {n: d for n, _, d in GBUFFER_LAYOUT}[name]
        return self._read(name, dtype, comps, 0, 0, *self.size)

    def release(self) -> None:
        self.fbo.release()
        for texture in self.textures.values():
            texture.release()
        self.depth.release()


class ColorTarget:
    """One colour texture and its framebuffer (no depth: screen passes run with the test off)."""

    def __init__(self, ctx, size, components: int = 4, dtype: str = "f1", linear: bool = False):
        self.size = tuple(size)
        self.texture = screen_texture(ctx.texture(self.size, components, dtype=dtype), linear)
        self.fbo = ctx.framebuffer([self.texture])
        self.components = components

    def read_rgb(self) -> np.ndarray:
        """(H, W, 3) uint8, top row first."""
        data = self.fbo.read(components=3)
        return np.frombuffer(data, np.uint8).reshape(self.size[1], self.size[0], 3)[::-1].copy()

    def release(self) -> None:
        self.fbo.release()
        self.texture.release()


class ShadowMaps:
    """One D32F depth texture per cascade (the original avoided texture arrays for WebGL)."""

    def __init__(self, ctx, gl: RawGL, size: int, cascades: int):
        self.size, self.cascades = int(size), int(cascades)
        self.textures = [screen_texture(gl.depth32f_texture((self.size, self.size)))
                         for _ in range(self.cascades)]
        self.fbos = [ctx.framebuffer(depth_attachment=t) for t in self.textures]

    def release(self) -> None:
        for fbo, texture in zip(self.fbos, self.textures):
            fbo.release()
            texture.release()


class Targets:
    """Every target a frame may need, created on first need and kept while the size holds."""

    def __init__(self, ctx, gl: RawGL):
        self.ctx, self.gl = ctx, gl
        self.size = None
        self.compact = False
        self.gbuffer: GBuffer | None = None
        self.sky: ColorTarget | None = None
        self.output: ColorTarget | None = None
        self.ssao: tuple[ColorTarget, ColorTarget] | None = None
        self.ssao_low: tuple[ColorTarget, ColorTarget] | None = None
        self.shadows: ShadowMaps | None = None

    def ensure(self, size, compact: bool = False) -> None:
        size = tuple(size)
        if size == self.size and compact == self.compact:
            return
        self.release()
        self.size, self.compact = size, compact
        if compact:
            from .compact_gbuffer import CompactGBuffer
            self.gbuffer = CompactGBuffer(self.ctx, self.gl, size)
        else:
            self.gbuffer = GBuffer(self.ctx, self.gl, size)
        self.sky = ColorTarget(self.ctx, (1, size[1]), linear=True)
        self.output = ColorTarget(self.ctx, size)

    def ensure_ssao(self):
        if self.ssao is None:
            self.ssao = (ColorTarget(self.ctx, self.size, 1, linear=True),
                         ColorTarget(self.ctx, self.size, 1, linear=True))
        return self.ssao

    def ensure_ssao_low(self):
        """Half-size pair for the half-resolution SSAO (linear for the blur; the upsampler fetches texels)."""
        if self.ssao_low is None:
            low = (max(1, self.size[0] // 2), max(1, self.size[1] // 2))
            self.ssao_low = (ColorTarget(self.ctx, low, 1, linear=True), ColorTarget(self.ctx, low, 1, linear=True))
        return self.ssao_low

    def ensure_shadows(self, size: int, cascades: int) -> ShadowMaps:
        s = self.shadows
        if s is None or s.size != size or s.cascades != cascades:
            if s is not None:
                park_framebuffer(self.ctx)
                s.release()
            self.shadows = ShadowMaps(self.ctx, self.gl, size, cascades)
        return self.shadows

    def release(self) -> None:
        park_framebuffer(self.ctx)
        for target in (self.gbuffer, self.sky, self.output, self.shadows):
            if target is not None:
                target.release()
        for target in (*(self.ssao or ()), *(self.ssao_low or ())):
            target.release()
        self.gbuffer = self.sky = self.output = self.ssao = self.ssao_low = self.shadows = None
        self.size = None
