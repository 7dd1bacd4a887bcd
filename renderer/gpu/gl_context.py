"""The renderer's GL context, and (re-exported) the raw GL calls moderngl does not offer.

The context comes from the one factory (``shaderkit.gl.create_context``: standalone EGL,
a ``CompilerUnavailableError`` saying why when there is no GL).  Every raw GL entry point is
bound in ``rawgl`` (its docstring lists them and why moderngl lacks each); ``RawGL``,
``DepthGL``, ``TimerQueries`` and ``TextureFormat`` are importable from here too.
"""

from __future__ import annotations

from shaderkit.gl import create_context as _create_context

from .rawgl import (  # noqa: F401  (re-exported)
    DepthGL,
    RawGL,
    TextureFormat,
    TimerQueries,
)


def create_context(require: int = 330):
    """The standalone EGL context (raises CompilerUnavailableError with the reason)."""
    return _create_context(require)


def park_framebuffer(ctx) -> None:
    """Bind framebuffer 0 before releasing framebuffers: moderngl re-binds the last used one
    after creating the next, and binding a deleted name is GL_INVALID_OPERATION."""
    ctx.detect_framebuffer(0).use()


def screen_texture(texture, linear: bool = False):
    """A render target read texel for texel (nearest, clamped), or filtered where ``linear``."""
    import moderngl

    texture.filter = (moderngl.LINEAR, moderngl.LINEAR) if linear else (moderngl.NEAREST, moderngl.NEAREST)
    texture.repeat_x = texture.repeat_y = False
    return texture
