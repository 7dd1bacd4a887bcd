#version 300 es
// No default precision for float in an ES fragment shader.
#include "colors.glsl"
out highp vec4 frag_color;
void main() {
    frag_color = vec4(color_of(0.5));
}
