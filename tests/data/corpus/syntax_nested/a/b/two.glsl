#ifndef TWO_GLSL
#define TWO_GLSL
#include "c/three.glsl"
float two() { return three(); }
#endif
