"""The terrain renderer's three uniform blocks, as the original declares them.

Sizes 160 / 416 / 352 bytes (the original's code and a real driver; its report's 152 / 336
do not match the code).  Regenerate the GLSL headers with ``python -m shaderkit.renderer.scene.ubo_blocks``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from shaderkit.resources import bundled_shader_root
from shaderkit.ubo import Field, UniformBlock, write_block_headers

_IDENTITY4 = tuple(tuple(1.0 if r == c else 0.0 for c in range(4)) for r in range(4))
_SUN_DIR = tuple(v / math.sqrt(3.0) for v in (1.0, -1.0, -1.0)) + (0.0,)


def _uint(name: str, default: int, doc: str = "") -> Field:
    return Field(name, "uint", default=default, doc=doc)


SHARED_CONFIG = UniformBlock("shared_config", "conf", 0, [
    Field("sun_light", "vec4", default=(1, 1, 1, 0.25), doc="rgb colour, a intensity"),
    Field("sun_light_dir", "vec4", default=_SUN_DIR, doc="direction the light travels, w = 0"),
    Field("amb_light", "vec4", default=(1, 1, 1, 0.5), doc="rgb colour, a intensity"),
    Field("material_color", "vec4", default=(0.5, 0.5, 0.5, 0),
          doc="rgb mixed into the ortho albedo by a"),
    Field("material_light_response", "vec4", default=(1.5, 3.0, 0.0, 32.0),
          doc="ambient, diffuse, specular factors, shininess"),
    Field("curtain_settings", "vec4", default=(1, 0, 150, 0),
          doc="x mode (0 off, 1 normal, 2 highlight, 3 hide non-curtain), "
              "y height mode (0 fixed, 1 automatic), z reference height"),
    Field("overlay_strength", "float", default=0.5),
    Field("ssao_falloff_to_value", "float", default=0.5),
    Field("pad0", "float", doc="padding"),
    Field("pad1", "float", doc="padding"),
    _uint("phong_enabled", 0),
    _uint("wireframe_mode", 0),
    _uint("normal_mode", 1, "0 per fragment (dFdx/dFdy), 1 finite differences per vertex"),
    _uint("overlay_mode", 0),
    _uint("overlay_postshading_enabled", 0),
    _uint("ssao_enabled", 0),
    _uint("ssao_kernel", 32, "5..64"),
    _uint("ssao_range_check", 1),
    _uint("ssao_blur_kernel_size", 1, "0..2"),
    _uint("height_lines_enabled", 0),
    _uint("csm_enabled", 0),
    _uint("overlay_shadowmaps_enabled", 0),
], doc="Shading settings shared by every pass (instance conf).")


def _matrix(name: str, doc: str) -> Field:
    return Field(name, "mat4", default=_IDENTITY4, doc=doc)


CAMERA_CONFIG = UniformBlock("camera_config", "camera", 1, [
    Field("position", "vec4", default=(0, 0, 0, 1), doc="camera world position, w = 1"),
    _matrix("view", "rotation only: the camera sits at the origin"),
    _matrix("proj", "projection"),
    _matrix("view_proj", "proj * view"),
    _matrix("inv_view_proj", "inverse(view_proj)"),
    _matrix("inv_view", "inverse(view)"),
    _matrix("inv_proj", "inverse(proj)"),
    # (1, 1) rather than zeros: shaders divide by it before the first frame sets it.
    Field("viewport_size", "vec2", default=(1, 1), doc="pixels"),
    Field("pad", "vec2", doc="padding"),
], doc="The current camera (instance camera).")

SHADOW_CONFIG = UniformBlock("shadow_config", "shadow", 2, [
    Field("light_space_view_proj_matrix", "mat4", array=4, default=(_IDENTITY4,) * 4,
          doc="one per shadow cascade"),
    Field("cascade_planes", "float", array=5, default=(1, 2000, 4000, 10000, 100000),
          doc="cascade split distances (std140 stride 16)"),
    Field("shadowmap_size", "vec2", default=(4096, 4096), doc="texels"),
    Field("pad", "vec2", doc="padding"),
], doc="Cascaded shadow maps (instance shadow).")

TERRAIN_BLOCKS = (SHARED_CONFIG, CAMERA_CONFIG, SHADOW_CONFIG)

DEFAULT_HEADER_DIR = bundled_shader_root() / "ubo"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out_dir = Path(args[0]) if args else DEFAULT_HEADER_DIR
    for path in write_block_headers(TERRAIN_BLOCKS, out_dir):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
