#version 330
#extension GL_GOOGLE_cpp_style_line_directive : require
#line 7 "shaders/terrain.frag"
out vec4 color;
void main() { color = vec4(missing); }
