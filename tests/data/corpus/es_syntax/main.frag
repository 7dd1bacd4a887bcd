#version 300 es
precision mediump float;
#include "inc/a.glsl"
out vec4 frag_color;
void main() { frag_color = vec4(a_value()); }
