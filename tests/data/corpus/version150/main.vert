#version 150
// Desktop GLSL 1.50: #line would mean N + 1 here; shaderkit emits none.
#include "vs/attributes.glsl"
void main() {
    vec4 p = transform(position);
    gl_Position = p.xyz;  // ERROR: type, vec3 assigned to vec4
}
