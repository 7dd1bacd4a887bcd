// ssao_blur.frag: one direction of the separable Gaussian blur of the SSAO buffer
// (REFERENCE section 7), linear-sampling weights; level = ssao_blur_kernel_size (0 none, 1, 2).
//
// As in the original, the two directions' scaling is swapped: SSAO_BLUR_DIRECTION 0 (the
// "horizontal" pass) steps along v with 1 / viewport width, 1 (the "vertical" pass) steps
// along u with 1 / viewport height. Run 0 then 1 (ping-pong).
// SSAO_BLUR_FIX 1: direction 0 steps along u, 1 along v, by one texel of the SSAO target itself
// (textureSize), so it is also right for the half-resolution buffer.
//
// SSAO_BLUR_SKY 1 (not the original): taps on sky texels (G-buffer w < 0, where the SSAO pass
// wrote ssao_falloff_to_value) get weight 0 and the rest are renormalised, so the sky's value
// does not bleed into the terrain along the horizon; a sky pixel keeps its own value.
//
// Uniforms: texin_ssao (R8), texin_position or texin_depth (SSAO_BLUR_SKY 1,
//           gbuffer_position.glsl), plus the UBOs.
// Defines read:
//   SSAO_BLUR_DIRECTION  int  default 0  0 first pass ("horizontal"), 1 second pass ("vertical")
//   SSAO_BLUR_FIX        int  default 0  0 the original's swapped scaling, 1 fixed
//   SSAO_BLUR_SKY        int  default 0  0 the original, 1 sky taps weight 0
//   POSITION_FROM_DEPTH  int  default 0  see gbuffer_position.glsl (read with SSAO_BLUR_SKY 1)
// Includes: precision.glsl, ubo/camera_config.glsl, ubo/shared_config.glsl, gbuffer_position.glsl
//           (SSAO_BLUR_SKY 1)
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"

#ifndef SSAO_BLUR_SKY
#define SSAO_BLUR_SKY 0
#endif
#if SSAO_BLUR_SKY != 0 && SSAO_BLUR_SKY != 1
#error SSAO_BLUR_SKY must be 0 or 1
#endif
#if SSAO_BLUR_SKY == 1
#include "gbuffer_position.glsl"
#endif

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

#if SSAO_BLUR_SKY == 1
// one linear tap done by hand: (sum of value * weight, sum of weight) over its 2 x 2 texels,
// sky texels (the G-buffer at the texel's centre, where the SSAO pass read it) left out
highp vec2 blur_tap(highp vec2 uv, highp float weight) {
    highp vec2 size = vec2(textureSize(texin_ssao, 0));
    highp vec2 f = uv * size - 0.5;
    highp vec2 base = floor(f);
    highp vec2 t = f - base;
    highp vec2 sum = vec2(0.0);
    for (int j = 0; j < 2; ++j) {
        for (int i = 0; i < 2; ++i) {
            highp vec2 texel = clamp(base + vec2(float(i), float(j)), vec2(0.0), size - 1.0);
            highp float w = (i == 0 ? 1.0 - t.x : t.x) * (j == 0 ? 1.0 - t.y : t.y) * weight;
            if (w <= 0.0 || gbuffer_position((texel + 0.5) / size).w < 0.0) continue;
            sum += vec2(texelFetch(texin_ssao, ivec2(texel), 0).r * w, w);
        }
    }
    return sum;
}
#endif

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
#if SSAO_BLUR_SKY == 1
    if (gbuffer_position(texcoords).w < 0.0) {
        out_ssao = texture(texin_ssao, texcoords).r;
        return;
    }
    highp vec2 sum = blur_tap(texcoords, BLUR_WEIGHTS[first]);
    for (int i = 1; i <= level; ++i) {
        highp vec2 offset = step_uv * BLUR_OFFSETS[first + i];
        sum += blur_tap(texcoords + offset, BLUR_WEIGHTS[first + i]);
        sum += blur_tap(texcoords - offset, BLUR_WEIGHTS[first + i]);
    }
    out_ssao = sum.y > 0.0 ? sum.x / sum.y : texture(texin_ssao, texcoords).r;
#else
    highp float ao = texture(texin_ssao, texcoords).r * BLUR_WEIGHTS[first];
    for (int i = 1; i <= level; ++i) {
        highp vec2 offset = step_uv * BLUR_OFFSETS[first + i];
        ao += texture(texin_ssao, texcoords + offset).r * BLUR_WEIGHTS[first + i];
        ao += texture(texin_ssao, texcoords - offset).r * BLUR_WEIGHTS[first + i];
    }
    out_ssao = ao;
#endif
}
