// Three levels of includes: main.frag -> material.glsl -> detail/noise.glsl -> detail/hash.glsl
#include "material.glsl"
#include "material.glsl"
out vec4 frag_color;

void main() {
    vec3 base = material_color(vec2(0.5));
    frag_color = vec4(base * exposure, 1.0);  // ERROR: undeclared 'exposure'
}
