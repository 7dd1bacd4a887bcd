#version 330
#include "uniforms_vs.glsl"
void main() { gl_Position = vec4(u_tint, 1.0); }
