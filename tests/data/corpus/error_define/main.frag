#version 330
// Built with -D QUALITY=3
#include "limits.glsl"
out vec4 frag_color;
void main() { frag_color = vec4(float(QUALITY)); }
