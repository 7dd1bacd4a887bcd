#pragma once
#include "b.glsl"
float a_value() { return b_value(); }
