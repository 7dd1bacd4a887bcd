#ifndef LEFT_GLSL
#define LEFT_GLSL
#include "common.glsl"
float left_value() {
    return common_scale(left_gain);  // ERROR: undeclared 'left_gain'
}
#endif
