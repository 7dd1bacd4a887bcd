#pragma once
// Found in first/ although palette.glsl lives in second/.
vec3 ramp(float t) {
    return vec3(t) + ramp_missing;  // ERROR: undeclared 'ramp_missing'
}
