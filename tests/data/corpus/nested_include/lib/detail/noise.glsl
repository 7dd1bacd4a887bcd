#pragma once
#include "hash.glsl"

float noise(vec2 p) {
    float h = hash(p);
    vec2 q = h;  // ERROR: type, float assigned to vec2
    return h + q.x;
}
