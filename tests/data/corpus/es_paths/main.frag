precision mediump float;
// Compiled for gl330 and for es300: each target sees one branch.
#include "platform.glsl"
out vec4 frag_color;
void main() {
    frag_color = vec4(platform_value());
}
