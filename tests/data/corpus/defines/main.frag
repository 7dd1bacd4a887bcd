#version 330
#extension GL_ARB_explicit_attrib_location : enable
// Built with -D MODE=2 -D TINT=vec3(0.5) -D USE_FOG: the defines go after the #extension line.
out vec4 frag_color;
#ifdef USE_FOG
#include "fog.glsl"
#endif

void main() {
    float t = TINT;  // ERROR: type, TINT is a vec3
#if MODE == 2
    frag_color = vec4(mode_two_color, 1.0);  // ERROR: undeclared 'mode_two_color'
#else
    frag_color = vec4(never_compiled);
#endif
    frag_color.rgb = apply_fog(frag_color.rgb, t);
}
