#ifndef MATERIAL_GLSL
#define MATERIAL_GLSL
#include "detail/noise.glsl"

vec3 material_color(vec2 uv) {
    float n = noise(uv);
    vec3 tint = vec3(n) * roughness;  // ERROR: undeclared 'roughness'
    return tint;
}
#endif
