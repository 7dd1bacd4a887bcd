#version 330
out vec4 color;
#extension GL_EXT_not_a_thing : warn
void main() { color = vec4(1.0); }
