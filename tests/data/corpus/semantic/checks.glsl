#ifndef CHECKS_GLSL
#define CHECKS_GLSL
struct Light { vec3 dir; float power; };
float checks(vec2 s) {
    float total = 0.0;
    total += 1.0;
    float total = 2.0;  // ERROR: type, redeclaration of 'total'
    vec3 v = vec3(1.0, 2.0, 3.0, 4.0);  // ERROR: type, too many constructor arguments
    int i = 1.5;  // ERROR: type, float assigned to int
    bool flag = 1;  // ERROR: type, int assigned to bool
    float arr[3];
    arr[5] = 1.0;  // ERROR: type, constant index out of range
    Light l;
    l.colour = v;  // ERROR: type, no such struct member
    break;  // ERROR: type, break outside a loop
    return total + s.x + float(i) + (flag ? 1.0 : 0.0) + arr[0];
}
#endif
