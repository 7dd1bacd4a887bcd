// shadowmap.frag: depth-only pass of one shadow cascade: no colour output, the rasteriser
// writes gl_FragCoord.z into the cascade's D32F depth map.
//
// Defines read: none.
// Includes: precision.glsl

#include "precision.glsl"

void main() {
}
