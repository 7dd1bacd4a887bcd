#version 330
/*
 * A long header comment.
 *
 * It spans several lines, and mentions #include "not_here.glsl" which must not be read.
 */
#include "lib.glsl" /* a removed directive that opens a comment: C (and Mesa, glslang) join
   the line that closes it to the directive */
float opened_by_include = comment_missing;  // ERROR: undeclared 'comment_missing', after a comment opened on an #include line
out vec4 frag_color;
void main() {
    float a = 1.0; /* a comment that starts mid-line
    and ends */ a = a + after_mid_comment;  // ERROR: undeclared 'after_mid_comment', on the line a comment closes
    /* one */ /* two */ vec2 b = a;  // ERROR: type, float assigned to vec2, after two comments
    /* a comment
       over
       three lines */
    frag_color = vec4(lib_value() + a + b.x + after_block);  // ERROR: undeclared 'after_block'
}
