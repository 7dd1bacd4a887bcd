#ifndef CRLF_LIB
#define CRLF_LIB
#define CRLF_SCALE(x) \
    ((x) * 0.5)
float crlf_value() {
    float v = CRLF_SCALE(crlf_input);  // ERROR: undeclared 'crlf_input'
    vec2 w = v;  // ERROR: type, float assigned to vec2
    return v + w.x;
}
#endif
