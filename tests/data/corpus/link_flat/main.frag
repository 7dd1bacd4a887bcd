precision mediump float;
#include "flat_in.glsl"
out vec4 frag_color;
void main() { frag_color = vec4(v_layer); }
