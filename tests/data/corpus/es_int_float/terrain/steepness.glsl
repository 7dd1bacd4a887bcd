#ifndef STEEPNESS_GLSL
#define STEEPNESS_GLSL
float steepness(float slope) {
    float limit = 60;  // ERROR: es, int initializer for a float
    if (slope > 45) {  // ERROR: es, float > int
        return slope * 2;  // ERROR: es, float * int
    }
    return limit;
}
#endif
