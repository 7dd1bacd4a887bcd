#ifndef TRANSFORM_GLSL
#define TRANSFORM_GLSL
uniform mat4 mvp;
vec4 transform(vec3 p) {
    return mvp * vec4(p, one);  // ERROR: undeclared 'one'
}
vec4 transform_normal(vec3 n) {
    return mvp * n;  // ERROR: type, mat4 * vec3
}
#endif
