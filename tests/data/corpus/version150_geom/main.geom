#version 150
layout(triangles) in;
layout(triangle_strip, max_vertices = 3) out;
#include "emit.glsl"
void main() {
    for (int i = 0; i < 3; ++i) {
        emit(gl_in[i].gl_Position);
    }
    EndPrimitive();
}
