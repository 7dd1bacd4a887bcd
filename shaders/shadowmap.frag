// shadowmap.frag: depth-only pass of one shadow cascade: no colour output, the rasteriser
// writes gl_FragCoord.z into the cascade's D32F depth map. GLSL ES: fragments over no data
// (var_nodata above 0.5) are discarded, as in tile.frag; desktop GL clips them in the vertex
// stage (tile_geometry.glsl). What is not drawn casts no shadow.
//
// Defines read: none.
// Includes: precision.glsl

#include "precision.glsl"

#ifdef GL_ES
in highp float var_nodata;
#endif

void main() {
#ifdef GL_ES
    if (var_nodata > 0.5) discard;
#endif
}
