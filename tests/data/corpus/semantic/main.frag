precision mediump float;
// Compiled for gl330 and es300; every error here is an error in both.
#include "checks.glsl"
uniform float u_gain;
in vec2 v_uv;
out vec4 frag_color;
const float LIMIT = 1.0;

vec3 to_color(float x) {
    return x;  // ERROR: type, returns float from a vec3 function
}
void nothing() {
    return 1.0;  // ERROR: type, void function returns a value
}
void main() {
    float a = max(1.0);  // ERROR: type, max() with one argument
    float b = shade_missing(a);  // ERROR: undeclared 'shade_missing', a function
    LIMIT = 2.0;  // ERROR: type, assignment to a const
    u_gain = 3.0;  // ERROR: type, assignment to a uniform
    v_uv = vec2(0.0);  // ERROR: type, assignment to an input
    vec2 s = v_uv.xyz;  // ERROR: type, swizzle out of range for vec2
    frag_color = vec4(to_color(a + b), checks(s));
}
