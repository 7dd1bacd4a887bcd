#ifndef RIGHT_GLSL
#define RIGHT_GLSL
#include "common.glsl"
float right_value() {
    bool flag = common_scale(2.0);  // ERROR: type, float assigned to bool
    return flag ? 1.0 : 0.0;
}
#endif
