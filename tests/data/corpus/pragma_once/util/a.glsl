#pragma once
#include "shared.glsl"
float a() { return shared_value(); }
