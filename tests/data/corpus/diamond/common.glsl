// Included twice (by left.glsl and right.glsl): the guard keeps one copy.
#ifndef COMMON_GLSL
#define COMMON_GLSL
float common_scale(float x) {
    return x * common_gain;  // ERROR: undeclared 'common_gain'
}
vec3 common_axis() {
    return vec3(1.0, 0.0);  // ERROR: type, too few components for vec3
}
#endif
