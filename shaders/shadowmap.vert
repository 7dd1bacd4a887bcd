// shadowmap.vert: depth-only pass of one shadow cascade (REFERENCE section 7).
//
// The same tile mesh as the geometry pass (tile_geometry.glsl: grid, curtain, heights),
// transformed by the cascade's light matrix; the matrices act on camera-relative positions.
// Draw once per cascade with current_layer = 0 .. SHADOW_CASCADES - 1. Terrain over no data casts
// no shadow: clipped here on desktop GL (tile_geometry.glsl), discarded by shadowmap.frag on ES.
//
// Uniforms: current_layer (int), plus tile_geometry.glsl's (tile_bounds, height_texture).
// Defines read:
//   CURTAIN_MODE  int  default 1  0 off (curtains collapse), 1-3 curtains drawn (same text)
// Includes: precision.glsl, ubo/shadow_config.glsl, tile_geometry.glsl (ubo/camera_config.glsl,
//           ubo/shared_config.glsl)

#include "precision.glsl"
#include "ubo/shadow_config.glsl"
#include "tile_geometry.glsl"

uniform highp int current_layer;

#ifdef GL_ES
out highp float var_nodata;  // shadowmap.frag discards above 0.5 (desktop GL clips: tile_geometry.glsl)
#endif

void main() {
    TileVertex v = tile_vertex(gl_VertexID);
#ifdef GL_ES
    var_nodata = v.nodata;
#endif
    gl_Position = shadow.light_space_view_proj_matrix[current_layer] * vec4(v.position, 1.0);
}
