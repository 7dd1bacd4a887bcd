/* lib.glsl: the first line is a comment,
   #define NOT_A_MACRO 1
   and so is this one */
float lib_value() {
    return NOT_A_MACRO;  // ERROR: undeclared 'NOT_A_MACRO', its #define was inside a comment
}
