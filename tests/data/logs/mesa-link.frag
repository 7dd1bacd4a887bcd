#version 330
in vec4 v_normal;
out vec4 color;
void main() { color = v_normal; }
