#ifndef BANDS_GLSL
#define BANDS_GLSL
#include "curve.glsl"
float bands(float x) {
    float levels[BANDS];
    levels[BANDS] = x;  // ERROR: type, constant index 3 out of range (BANDS=3)
    return curve(levels[0]) * CONTRAST;
}
#endif
