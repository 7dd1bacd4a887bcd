#version 150
#include "inputs.glsl"
out vec4 frag_color;
void main() { frag_color = vec4(v_color, 0.0, 1.0); }
