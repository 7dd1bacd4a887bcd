#pragma once
in vec3 position;
#include "transform.glsl"
