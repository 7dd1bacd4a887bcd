#pragma once
#include "../util/shared.glsl"
float b() { return shared_value() * 2.0; }
