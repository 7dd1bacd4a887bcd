#version 150
/* GLSL 1.50 with CRLF line ends and -D BANDS=3 -D CONTRAST=1.5:
   the defines go right after #version. */
#include "bands.glsl"
out vec4 frag_color;
void main() {
    float b = bands(0.5);
    frag_color = vec4(b, b, b);  // ERROR: type, three components for a vec4
}
