#version 330
#include "shared/fs_io.glsl"
out vec4 frag_color;
void main() { frag_color = v_normal; }
