// Interpolation qualifiers must match (Mesa checks it; glslang -l does not).
#include "flat_io.glsl"
void main() { gl_Position = vec4(0.0); v_layer = 1.0; }
