#ifndef MACROS_GLSL
#define MACROS_GLSL
#define BLEND(x, y) \
    mix((x), (y), \
        0.5)
#define LONG_CONSTANT \
    3.0
float scaled(float v) {
    return v * LONG_CONSTANT * macro_missing;  // ERROR: undeclared 'macro_missing', after multi-line #defines
}
#endif
