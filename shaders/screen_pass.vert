// screen_pass.vert: full-screen pass: one oversized triangle from gl_VertexID (no vertex buffer;
// draw 3 vertices). Vertices (-1,-1), (3,-1), (-1,3) cover the viewport; texcoords are 0..1 over it.
// As in the original, z = 1 (the far plane): draw screen passes with the depth test off.
//
// Outputs: texcoords (vec2).
// Defines read: none.
// Includes: precision.glsl

#include "precision.glsl"

out highp vec2 texcoords;

void main() {
    highp vec2 corner = vec2(float((gl_VertexID & 1) * 4 - 1), float((gl_VertexID >> 1) * 4 - 1));
    gl_Position = vec4(corner, 1.0, 1.0);
    texcoords = corner * 0.5 + 0.5;
}
