#include "io/vs.glsl"
void main() { gl_Position = vec4(0.0); v_height = 1.0; }
