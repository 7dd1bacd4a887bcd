"""The one factory for a headless OpenGL context (moderngl over EGL; Mesa llvmpipe here and in CI)."""

from __future__ import annotations

from .errors import CompilerUnavailableError


def create_context(require: int = 330):
    """A standalone EGL context, or CompilerUnavailableError saying why there is none."""
    try:
        import moderngl
    except ImportError as err:
        raise CompilerUnavailableError(f"moderngl is not installed: {err}") from None
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=require)
    except Exception as err:  # glcontext raises plain Exception subclasses for missing EGL
        raise CompilerUnavailableError(
            f"no headless OpenGL {require // 100}.{require % 100 // 10} context through EGL: {err} "
            "(install Mesa's EGL: apt-get install libegl1 libgl1-mesa-dri)") from None
