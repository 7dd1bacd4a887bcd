#pragma once
/* outer.glsl:
   includes inner.glsl */
#include "inner.glsl"
float outer() { return inner() * 2.0; }
