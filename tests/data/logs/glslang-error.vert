#version 330
void main() {
#error shading mode not supported
}
