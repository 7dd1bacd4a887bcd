#pragma once
/* GLSL 1.50
   shading */
float shade(float x) {
    return x +* 2.0;  // ERROR: syntax, '+*'
}
