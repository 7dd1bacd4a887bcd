#version 150
#include "shading.glsl"
out vec4 frag_color;
void main() {
    frag_color = vec4(shade(0.5));
}
