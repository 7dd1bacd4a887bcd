#ifndef EMIT_GLSL
#define EMIT_GLSL
void emit(vec4 p) {
    gl_Position = p * geom_scale;  // ERROR: undeclared 'geom_scale'
    EmitVertex();
}
#endif
