precision mediump float;
// Valid desktop GLSL 3.30; GLSL ES 3.00 has no implicit int -> float.
#include "terrain/steepness.glsl"
out vec4 frag_color;
void main() {
    frag_color = vec4(steepness(30.0));
}
