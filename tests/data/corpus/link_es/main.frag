precision mediump float;
#include "io/fs.glsl"
out vec4 frag_color;
void main() { frag_color = v_height; }
