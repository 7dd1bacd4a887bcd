#ifndef ONE_GLSL
#define ONE_GLSL
#include "b/two.glsl"
float one() { return two(); }
#endif
