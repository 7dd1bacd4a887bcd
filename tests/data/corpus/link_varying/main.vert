#version 330
#include "shared/vs_io.glsl"
void main() {
    gl_Position = vec4(0.0);
    v_normal = vec3(0.0, 0.0, 1.0);
}
