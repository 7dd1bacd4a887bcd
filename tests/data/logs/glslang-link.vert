#version 330
out vec3 v_normal;
void main() { gl_Position = vec4(0.0); v_normal = vec3(0.0); }
