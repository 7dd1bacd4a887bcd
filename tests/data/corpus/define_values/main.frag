#version 330
// Built with -D SAMPLES=4 -D WEIGHT=0.25 -D GAIN=2.0
out vec4 frag_color;
float weights[SAMPLES];
#define HALF(v) ((v) * 0.5)

void main() {
    weights[SAMPLES] = WEIGHT;  // ERROR: type, constant index 4 out of range (SAMPLES=4)
    int n = WEIGHT;  // ERROR: type, WEIGHT is a float
    float h = HALF(half_missing);  // ERROR: undeclared 'half_missing', a macro argument
    frag_color = vec4(weights[0] * GAIN * float(n) * h);
}
