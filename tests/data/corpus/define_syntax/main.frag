#version 330
// Built with -D GAIN=2.0) : the stray parenthesis breaks the line that uses it.
#include "gain.glsl"
out vec4 frag_color;

void main() {
    frag_color = vec4(gain(1.0));
}
