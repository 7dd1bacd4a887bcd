precision mediump float;
// ES 3.00 allows line continuations without any extension.
out vec4 frag_color;
#define TERM(a, b) \
    ((a) + \
     (b))
void main() {
    float x = TERM(1.0, 2.0);
    float y = x + \
        es_undeclared;  // ERROR: undeclared 'es_undeclared', on the second line of a continued line
    frag_color = vec4(TERM(x, y) > 1);  // ERROR: es, no implicit int -> float
}
