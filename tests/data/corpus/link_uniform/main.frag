#version 330
#include "uniforms_fs.glsl"
out vec4 frag_color;
void main() { frag_color = u_tint; }
