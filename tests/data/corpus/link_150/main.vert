#version 150
#include "varyings.glsl"
in vec3 position;
void main() { gl_Position = vec4(position, 1.0); v_color = position; }
