#version 330
// Built with -I first -I second: <common/x.glsl> comes from second/, "local.glsl" from src/.
#include <common/palette.glsl>
#include "local.glsl"
out vec4 frag_color;
void main() {
    frag_color = vec4(palette(0.5), local_value());
}
