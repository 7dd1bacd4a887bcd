#version 300 es
precision mediump float;
// CRLF, ES: a continuation and a block comment over CRLF line ends.
out vec4 frag_color;
#define SHADE(c) \
    vec4((c), 1.0)
void main() {
    /* two
       lines */ float level = 2;  // ERROR: es, no implicit int -> float
    frag_color = SHADE(vec3(level)) * es_missing;  // ERROR: undeclared 'es_missing'
}
