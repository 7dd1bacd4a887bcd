// CRLF everywhere; no #version: the target adds it.
#include "inc/outer.glsl"
out vec4 frag_color;
void main() {
    frag_color = vec4(outer());
}
