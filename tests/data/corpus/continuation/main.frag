#version 330
#extension GL_ARB_shading_language_420pack : enable
#include "macros.glsl"
out vec4 frag_color;

void main() {
    float a = 1.0 + \
        missing_after_continuation;  // ERROR: undeclared 'missing_after_continuation', on the second line of a continued line
    float b = BLEND(a, \
                    0.5);
    vec3 c = b;  // ERROR: type, float assigned to vec3, after a continued macro call
    // a line comment continued with a backslash \
    frag_color = vec4(this_is_still_comment);
    frag_color = vec4(c, after_comment_continuation);  // ERROR: undeclared 'after_comment_continuation', after a continued // comment
}
