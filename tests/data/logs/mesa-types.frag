#version 330
out vec4 color;
void main() {
    float x = vec3(1.0);
    color = texture(color, vec2(0.0));
}
