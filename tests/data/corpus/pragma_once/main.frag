#version 330
#include "util/a.glsl"
#include "util/b.glsl"
#include "util/shared.glsl"
out vec4 frag_color;
void main() {
    frag_color = vec4(a() + b() + shared_value());
    frag_color.x = top_missing;  // ERROR: undeclared 'top_missing', after three includes of shared.glsl
}
