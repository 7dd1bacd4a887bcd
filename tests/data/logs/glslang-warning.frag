#version 330
#extension GL_EXT_not_a_thing : warn
out vec4 color;
void main() { color = vec4(1.0); }
