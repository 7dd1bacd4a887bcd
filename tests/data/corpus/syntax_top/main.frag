#version 330
#include "helpers.glsl"
#include "helpers.glsl"
out vec4 frag_color;
void main() {
    float = helper();  // ERROR: syntax, declaration without a name
    frag_color = vec4(1.0);
}
