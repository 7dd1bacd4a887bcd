precision mediump float;
#include "inputs.glsl"
out vec4 frag_color;
void main() { frag_color = vec4(v_uv, v_depth, 1.0); }
