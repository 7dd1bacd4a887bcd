#version 300 es
precision mediump float;
#include "es/sampling.glsl"
out vec4 frag_color;
void main() {
    frag_color = sample_albedo(vec2(0.5)) + vec4(es_own_missing);  // ERROR: undeclared 'es_own_missing'
}
