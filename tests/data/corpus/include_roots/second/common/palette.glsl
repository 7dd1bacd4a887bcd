#pragma once
#include <common/ramp.glsl>
vec3 palette(float t) {
    return ramp(t) * palette_missing;  // ERROR: undeclared 'palette_missing'
}
