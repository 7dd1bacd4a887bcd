"""The renderer's GL context and the few raw GL calls moderngl does not offer.

The context comes from the one factory (``shaderkit.gl.create_context``: standalone EGL,
a ``CompilerUnavailableError`` saying why when there is no GL).  ``RawGL`` reaches past
moderngl through ``eglGetProcAddress`` for exactly three things:

- 32-bit float depth: moderngl's ``depth_texture()`` is DEPTH_COMPONENT24; the level-0 image
  is re-specified as DEPTH_COMPONENT32F, so the moderngl object (still a depth texture to it)
  can be attached and read as usual.
- integer clears: moderngl clears every attachment with glClearBufferfv, which is undefined
  for integer formats (Mesa writes the float's bit pattern); glClearBufferuiv is exact.
- format queries (internal format, depth bits and type) so tests check what the driver made.
"""

from __future__ import annotations

import ctypes
from typing import NamedTuple

from shaderkit.errors import CompilerUnavailableError
from shaderkit.gl import create_context as _create_context

GL_TEXTURE_2D = 0x0DE1
GL_TEXTURE0 = 0x84C0
GL_DEPTH_COMPONENT = 0x1902
GL_FLOAT = 0x1406
GL_COLOR = 0x1800
GL_DEPTH_COMPONENT24 = 0x81A6
GL_DEPTH_COMPONENT32F = 0x8CAC
GL_TEXTURE_INTERNAL_FORMAT = 0x1003
GL_TEXTURE_DEPTH_SIZE = 0x884A
GL_TEXTURE_DEPTH_TYPE = 0x8C16
GL_TEXTURE_RED_SIZE = 0x805C
GL_TEXTURE_RED_TYPE = 0x8C10

FORMAT_NAMES = {
    0x8051: "RGB8", 0x8814: "RGBA32F", 0x823A: "RG16UI", 0x8236: "R32UI", 0x8229: "R8",
    0x8058: "RGBA8", 0x881A: "RGBA16F", 0x8234: "R16UI", GL_DEPTH_COMPONENT24: "DEPTH_COMPONENT24",
    GL_DEPTH_COMPONENT32F: "DEPTH_COMPONENT32F", 0x8815: "RGB32F",
}
TYPE_NAMES = {0: "NONE", GL_FLOAT: "FLOAT", 0x8C17: "UNSIGNED_NORMALIZED", 0x1404: "INT",
              0x1405: "UNSIGNED_INT"}


def create_context(require: int = 330):
    """The standalone EGL context (raises CompilerUnavailableError with the reason)."""
    return _create_context(require)


def park_framebuffer(ctx) -> None:
    """Bind framebuffer 0 before releasing framebuffers: moderngl re-binds the last used one
    after creating the next, and binding a deleted name is GL_INVALID_OPERATION."""
    ctx.detect_framebuffer(0).use()


class TextureFormat(NamedTuple):
    internal_format: str
    depth_bits: int
    depth_type: str
    red_bits: int
    red_type: str


def gl_function(name: str, *argtypes):
    """A GL entry point (returning void) of the current context, through eglGetProcAddress."""
    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError as err:
        raise CompilerUnavailableError(f"libEGL.so.1 not loadable: {err}") from None
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    address = egl.eglGetProcAddress(name.encode())
    if not address:
        raise CompilerUnavailableError(f"GL function {name} not available")
    return ctypes.CFUNCTYPE(None, *argtypes)(address)


class RawGL:
    """GL entry points for the context current on this thread (the moderngl context)."""

    def __init__(self, ctx):
        self.ctx = ctx
        u, i, p = ctypes.c_uint, ctypes.c_int, ctypes.c_void_p
        fn = gl_function

        self._active_texture = fn("glActiveTexture", u)
        self._bind_texture = fn("glBindTexture", u, u)
        self._tex_image_2d = fn("glTexImage2D", u, i, i, i, i, i, u, u, p)
        self._get_level = fn("glGetTexLevelParameteriv", u, i, u, ctypes.POINTER(i))
        self._clear_uiv = fn("glClearBufferuiv", u, i, ctypes.POINTER(ctypes.c_uint * 4))

    def _with_texture(self, texture, action):
        # moderngl creates textures on its reserved unit; use it too and leave it unbound
        self._active_texture(GL_TEXTURE0 + self.ctx.default_texture_unit)
        self._bind_texture(GL_TEXTURE_2D, texture.glo)
        try:
            return action()
        finally:
            self._bind_texture(GL_TEXTURE_2D, 0)

    def depth32f_texture(self, size: tuple[int, int]):
        """A moderngl depth texture whose storage is DEPTH_COMPONENT32F (compare mode off)."""
        texture = self.ctx.depth_texture(size)
        w, h = size
        self._with_texture(texture, lambda: self._tex_image_2d(
            GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT32F, w, h, 0, GL_DEPTH_COMPONENT, GL_FLOAT, None))
        texture.compare_func = ""  # sampled as a plain sampler2D (.r = depth)
        return texture

    def texture_format(self, texture) -> TextureFormat:
        def query():
            out = []
            for pname in (GL_TEXTURE_INTERNAL_FORMAT, GL_TEXTURE_DEPTH_SIZE, GL_TEXTURE_DEPTH_TYPE,
                          GL_TEXTURE_RED_SIZE, GL_TEXTURE_RED_TYPE):
                value = ctypes.c_int()
                self._get_level(GL_TEXTURE_2D, 0, pname, ctypes.byref(value))
                out.append(value.value)
            return out
        fmt, depth_bits, depth_type, red_bits, red_type = self._with_texture(texture, query)
        return TextureFormat(FORMAT_NAMES.get(fmt, hex(fmt)), depth_bits,
                             TYPE_NAMES.get(depth_type, hex(depth_type)), red_bits,
                             TYPE_NAMES.get(red_type, hex(red_type)))

    def clear_uint(self, framebuffer, draw_buffer: int, value=(0, 0, 0, 0)) -> None:
        """Clear one integer colour attachment of ``framebuffer`` exactly."""
        framebuffer.use()
        data = (ctypes.c_uint * 4)(*value)
        self._clear_uiv(GL_COLOR, draw_buffer, ctypes.byref(data))


def screen_texture(texture, linear: bool = False):
    """A render target read texel for texel (nearest, clamped), or filtered where ``linear``."""
    import moderngl

    texture.filter = (moderngl.LINEAR, moderngl.LINEAR) if linear else (moderngl.NEAREST, moderngl.NEAREST)
    texture.repeat_x = texture.repeat_y = False
    return texture
