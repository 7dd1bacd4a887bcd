#ifndef HASH_GLSL
#define HASH_GLSL
float hash(vec2 p) {
    return fract(sin(dot(p, vec2(12.9898, 78.233))) * seed);  // ERROR: undeclared 'seed'
}
#endif
