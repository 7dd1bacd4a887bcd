precision highp float;
#include "left.glsl"
#include "right.glsl"
out vec4 frag_color;

void main() {
    frag_color = vec4(left_value() + right_value());
    frag_color.w = common_scale(1.0, 2.0);  // ERROR: type, no overload with two arguments
}
