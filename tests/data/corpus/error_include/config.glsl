#ifndef CONFIG_GLSL
#define CONFIG_GLSL
#include "require_quality.glsl"
#endif
