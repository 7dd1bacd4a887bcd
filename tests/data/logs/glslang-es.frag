#version 300 es
precision mediump float;
out vec4 color;
void main() {
    float height = 1.0;
    color = vec4(height > 60);
}
