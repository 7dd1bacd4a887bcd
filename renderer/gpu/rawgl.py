"""Every raw GL call of the renderer: what moderngl does not offer, through ``eglGetProcAddress``.

Each entry point is named once, in ``SIGNATURES``, and bound once per process (EGL 1.5: the
pointers eglGetProcAddress returns do not depend on the current context; each call goes to the
context current on the calling thread, the moderngl one).  What is used, and why:

- 32-bit float depth (``RawGL.depth32f_texture``; glActiveTexture, glBindTexture, glTexImage2D):
  moderngl's ``depth_texture()`` is DEPTH_COMPONENT24; the level-0 image is re-specified as
  DEPTH_COMPONENT32F, so the moderngl object (still a depth texture to it) is attached and read
  as usual.
- format queries (``RawGL.texture_format``; glGetTexLevelParameteriv): internal format, depth
  and red bits and types, so tests check what the driver made; moderngl reports none of them.
- integer clears (``clear_uint``; glClearBufferuiv): moderngl clears every attachment with
  glClearBufferfv, which is undefined for integer formats (Mesa writes the float's bit pattern).
- depth range [0, 1] (``DepthGL.zero_to_one``; glClipControl): reverse-Z for the compact
  G-buffer; moderngl has no clip control.
- draw buffers (``DepthGL.draw_buffers``; glDrawBuffers): routing a fragment output to GL_NONE;
  moderngl's ``Framebuffer.use()`` always draws to every attachment in order.
- GL_TIMESTAMP queries (``TimerQueries``; glGenQueries, glDeleteQueries, glQueryCounter,
  glGetQueryObjectiv, glGetQueryObjectui64v): polling a result without waiting; moderngl's
  ``Query`` has no GL_TIMESTAMP (glQueryCounter) and reads its results blocking.
"""

from __future__ import annotations

import ctypes
from contextlib import contextmanager
from typing import NamedTuple

from shaderkit.errors import CompilerUnavailableError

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
GL_LOWER_LEFT = 0x8CA1
GL_NEGATIVE_ONE_TO_ONE = 0x935E
GL_ZERO_TO_ONE = 0x935F
GL_QUERY_RESULT = 0x8866
GL_QUERY_RESULT_AVAILABLE = 0x8867

FORMAT_NAMES = {
    0x8051: "RGB8", 0x8814: "RGBA32F", 0x823A: "RG16UI", 0x8236: "R32UI", 0x8229: "R8",
    0x8058: "RGBA8", 0x881A: "RGBA16F", 0x8234: "R16UI", GL_DEPTH_COMPONENT24: "DEPTH_COMPONENT24",
    GL_DEPTH_COMPONENT32F: "DEPTH_COMPONENT32F", 0x8815: "RGB32F",
}
TYPE_NAMES = {0: "NONE", GL_FLOAT: "FLOAT", 0x8C17: "UNSIGNED_NORMALIZED", 0x1404: "INT",
              0x1405: "UNSIGNED_INT"}

_u, _i, _p = ctypes.c_uint, ctypes.c_int, ctypes.c_void_p
SIGNATURES = {  # every entry point used, with its argument types (all return void)
    "glActiveTexture": (_u,),
    "glBindTexture": (_u, _u),
    "glTexImage2D": (_u, _i, _i, _i, _i, _i, _u, _u, _p),
    "glGetTexLevelParameteriv": (_u, _i, _u, ctypes.POINTER(_i)),
    "glClearBufferuiv": (_u, _i, ctypes.POINTER(ctypes.c_uint * 4)),
    "glClipControl": (_u, _u),
    "glDrawBuffers": (_i, ctypes.POINTER(_u)),
    "glGenQueries": (_i, _p),
    "glDeleteQueries": (_i, _p),
    "glQueryCounter": (_u, _u),
    "glGetQueryObjectiv": (_u, _u, _p),
    "glGetQueryObjectui64v": (_u, _u, _p),
}
_BOUND: dict = {}


def _proc(name: str, *argtypes):
    """A GL entry point (returning void) through eglGetProcAddress."""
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


def entry(name: str):
    """The entry point ``name`` of ``SIGNATURES``, bound on first use (CompilerUnavailableError
    when there is no EGL or no such function)."""
    fn = _BOUND.get(name)
    if fn is None:
        fn = _BOUND[name] = _proc(name, *SIGNATURES[name])
    return fn


def _bind(*names: str) -> None:
    for name in names:  # at construction, so a missing function fails there
        entry(name)


def clear_uint(draw_buffer: int, value=(0, 0, 0, 0)) -> None:
    """Clear draw buffer ``draw_buffer`` of the bound framebuffer to integer ``value`` exactly."""
    data = (ctypes.c_uint * 4)(*value)
    entry("glClearBufferuiv")(GL_COLOR, draw_buffer, ctypes.byref(data))


class TextureFormat(NamedTuple):
    internal_format: str
    depth_bits: int
    depth_type: str
    red_bits: int
    red_type: str


class RawGL:
    """Float depth textures, format queries and integer clears for moderngl context ``ctx``."""

    def __init__(self, ctx):
        self.ctx = ctx
        _bind("glActiveTexture", "glBindTexture", "glTexImage2D", "glGetTexLevelParameteriv",
              "glClearBufferuiv")

    def _with_texture(self, texture, action):
        # moderngl creates textures on its reserved unit; use it too and leave it unbound
        entry("glActiveTexture")(GL_TEXTURE0 + self.ctx.default_texture_unit)
        entry("glBindTexture")(GL_TEXTURE_2D, texture.glo)
        try:
            return action()
        finally:
            entry("glBindTexture")(GL_TEXTURE_2D, 0)

    def depth32f_texture(self, size: tuple[int, int]):
        """A moderngl depth texture whose storage is DEPTH_COMPONENT32F (compare mode off)."""
        texture = self.ctx.depth_texture(size)
        w, h = size
        self._with_texture(texture, lambda: entry("glTexImage2D")(
            GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT32F, w, h, 0, GL_DEPTH_COMPONENT, GL_FLOAT, None))
        texture.compare_func = ""  # sampled as a plain sampler2D (.r = depth)
        return texture

    def texture_format(self, texture) -> TextureFormat:
        def query():
            out = []
            for pname in (GL_TEXTURE_INTERNAL_FORMAT, GL_TEXTURE_DEPTH_SIZE, GL_TEXTURE_DEPTH_TYPE,
                          GL_TEXTURE_RED_SIZE, GL_TEXTURE_RED_TYPE):
                value = ctypes.c_int()
                entry("glGetTexLevelParameteriv")(GL_TEXTURE_2D, 0, pname, ctypes.byref(value))
                out.append(value.value)
            return out
        fmt, depth_bits, depth_type, red_bits, red_type = self._with_texture(texture, query)
        return TextureFormat(FORMAT_NAMES.get(fmt, hex(fmt)), depth_bits,
                             TYPE_NAMES.get(depth_type, hex(depth_type)), red_bits,
                             TYPE_NAMES.get(red_type, hex(red_type)))

    def clear_uint(self, framebuffer, draw_buffer: int, value=(0, 0, 0, 0)) -> None:
        """Clear one integer colour attachment of ``framebuffer`` exactly."""
        framebuffer.use()
        clear_uint(draw_buffer, value)


class DepthGL:
    """Clip control and draw buffers (the compact G-buffer), on the current context."""

    def __init__(self):
        _bind("glClipControl", "glDrawBuffers", "glClearBufferuiv")

    @contextmanager
    def zero_to_one(self):
        entry("glClipControl")(GL_LOWER_LEFT, GL_ZERO_TO_ONE)
        try:
            yield
        finally:
            entry("glClipControl")(GL_LOWER_LEFT, GL_NEGATIVE_ONE_TO_ONE)

    def draw_buffers(self, buffers) -> None:
        data = (ctypes.c_uint * len(buffers))(*buffers)
        entry("glDrawBuffers")(len(buffers), data)

    def clear_uint(self, draw_buffer: int) -> None:
        """Clear draw buffer ``draw_buffer`` (of the draw buffers set) of the bound framebuffer to 0."""
        clear_uint(draw_buffer)


class TimerQueries:
    """GL_TIMESTAMP queries, polled without waiting; ``release`` deletes all it made."""

    def __init__(self):
        _bind("glGenQueries", "glDeleteQueries", "glQueryCounter", "glGetQueryObjectiv",
              "glGetQueryObjectui64v")
        self.made: list[int] = []

    def new_query(self) -> int:
        q = ctypes.c_uint()
        entry("glGenQueries")(1, ctypes.byref(q))
        self.made.append(q.value)
        return q.value

    def query_counter(self, q: int, target: int) -> None:
        entry("glQueryCounter")(q, target)

    def available(self, q: int) -> bool:
        v = ctypes.c_int()
        entry("glGetQueryObjectiv")(q, GL_QUERY_RESULT_AVAILABLE, ctypes.byref(v))
        return bool(v.value)

    def result(self, q: int) -> int:
        v = ctypes.c_uint64()
        entry("glGetQueryObjectui64v")(q, GL_QUERY_RESULT, ctypes.byref(v))
        return v.value

    def release(self) -> None:
        if self.made:
            ids = (ctypes.c_uint * len(self.made))(*self.made)
            entry("glDeleteQueries")(len(self.made), ids)
            self.made = []
