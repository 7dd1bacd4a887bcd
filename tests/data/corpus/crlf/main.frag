#version 330
#extension GL_ARB_shading_language_420pack : enable
// This file has CRLF line ends, crlf_lib.glsl too; lf_lib.glsl has LF.
#include "crlf_lib.glsl"
#include "lf_lib.glsl"
out vec4 frag_color;
/* a block comment
   over CRLF lines */
void main() {
    frag_color = vec4(crlf_value(), lf_value(), crlf_missing, 1.0);  // ERROR: undeclared 'crlf_missing'
}
