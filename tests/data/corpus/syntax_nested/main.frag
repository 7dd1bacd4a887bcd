#version 330
#include "a/one.glsl"
out vec4 frag_color;
void main() { frag_color = vec4(one()); }
