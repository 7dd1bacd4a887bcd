#version 330
#include "io.glsl"
void main() {
    position = position * 2.0;  // ERROR: type, assignment to a vertex input
    gl_Position = vec3(position);  // ERROR: type, vec3 assigned to vec4
    v_height = position.y;
}
