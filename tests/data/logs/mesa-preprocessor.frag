#version 330
out vec4 color;
void main() {
  #error   shading mode not supported
}
