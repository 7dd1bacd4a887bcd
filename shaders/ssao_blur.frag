// ssao_blur.frag: one direction of the separable Gaussian blur of the SSAO buffer
// (REFERENCE section 7), linear-sampling weights; level = ssao_blur_kernel_size (0 none, 1, 2).
//
// As in the original, the two directions' scaling is swapped: SSAO_BLUR_DIRECTION 0 (the
// "horizontal" pass) steps along v with 1 / viewport width, 1 (the "vertical" pass) steps
// along u with 1 / viewport height. Run 0 then 1 (ping-pong).
// SSAO_BLUR_FIX 1: direction 0 steps along u, 1 along v, by one texel of the SSAO target itself
// (textureSize), so it is also right for the half-resolution buffer.
//
// Uniforms: texin_ssao (R8), plus the UBOs.
// Defines read:
//   SSAO_BLUR_DIRECTION  int  default 0  0 first pass ("horizontal"), 1 second pass ("vertical")
//   SSAO_BLUR_FIX        int  default 0  0 the original's swapped scaling, 1 fixed
// Includes: precision.glsl, ubo/camera_config.glsl, ubo/shared_config.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"

#ifndef SSAO_BLUR_DIRECTION
#define SSAO_BLUR_DIRECTION 0
#endif
#if SSAO_BLUR_DIRECTION != 0 && SSAO_BLUR_DIRECTION != 1
#error SSAO_BLUR_DIRECTION must be 0 or 1
#endif
#ifndef SSAO_BLUR_FIX
#define SSAO_BLUR_FIX 0
#endif
#if SSAO_BLUR_FIX != 0 && SSAO_BLUR_FIX != 1
#error SSAO_BLUR_FIX must be 0 or 1
#endif

uniform lowp sampler2D texin_ssao;

in highp vec2 texcoords;
layout(location = 0) out lowp float out_ssao;

// per level L the entries from L(L+1)/2: level 0 {centre}, 1 {centre, 1}, 2 {centre, 1, 2}
const highp float BLUR_OFFSETS[6] = float[6](0.0, 0.0, 1.087, 0.0, 1.3846153846, 3.2307692308);
const highp float BLUR_WEIGHTS[6] = float[6](1.0, 0.4992, 0.2504, 0.2270270270, 0.3162162162, 0.0702702703);

void main() {
    int level = clamp(int(conf.ssao_blur_kernel_size), 0, 2);
    int first = level * (level + 1) / 2;
#if SSAO_BLUR_FIX == 1
    highp vec2 texel = 1.0 / vec2(textureSize(texin_ssao, 0));
#if SSAO_BLUR_DIRECTION == 0
    highp vec2 step_uv = vec2(texel.x, 0.0);
#else
    highp vec2 step_uv = vec2(0.0, texel.y);
#endif
#elif SSAO_BLUR_DIRECTION == 0
    highp vec2 step_uv = vec2(0.0, 1.0 / camera.viewport_size.x);
#else
    highp vec2 step_uv = vec2(1.0 / camera.viewport_size.y, 0.0);
#endif
    highp float ao = texture(texin_ssao, texcoords).r * BLUR_WEIGHTS[first];
    for (int i = 1; i <= level; ++i) {
        highp vec2 offset = step_uv * BLUR_OFFSETS[first + i];
        ao += texture(texin_ssao, texcoords + offset).r * BLUR_WEIGHTS[first + i];
        ao += texture(texin_ssao, texcoords - offset).r * BLUR_WEIGHTS[first + i];
    }
    out_ssao = ao;
}
