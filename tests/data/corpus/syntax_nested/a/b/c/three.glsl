#pragma once
float three() {
    vec3 v = vec3(1.0,, 2.0);  // ERROR: syntax, ',,'
    return v.x;
}
