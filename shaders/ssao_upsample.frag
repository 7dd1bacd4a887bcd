// ssao_upsample.frag: depth-aware upsampling of the half-resolution SSAO buffer to full size
// (report section 4.2, as in nvpro-samples/gl_ssao).
//
// Per full-resolution pixel: the 4 nearest low-resolution texels, bilinear weights times a
// depth weight 1 / (1 + (|d_low - d| / (0.01 d + 1))^2) where d_low is the G-buffer distance
// at the low texel's centre (the very pixel the SSAO pass shaded there) and d the pixel's own;
// sky texels get weight 0, so AO does not bleed across silhouettes. No usable neighbour (all
// sky or far off in depth): the nearest texel. Sky pixels get ssao_falloff_to_value.
//
// Uniforms: texin_ssao (R8, half size, NEAREST), texin_position or texin_depth
//           (gbuffer_position.glsl), plus the UBOs.
// Defines read:
//   POSITION_FROM_DEPTH  int  default 0  see gbuffer_position.glsl
// Includes: precision.glsl, ubo/camera_config.glsl, ubo/shared_config.glsl, gbuffer_position.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"
#include "gbuffer_position.glsl"

uniform lowp sampler2D texin_ssao;

in highp vec2 texcoords;
layout(location = 0) out lowp float out_ssao;

void main() {
    highp float dist = gbuffer_position(texcoords).w;
    if (dist < 0.0) {
        out_ssao = conf.ssao_falloff_to_value;
        return;
    }
    highp vec2 low_size = vec2(textureSize(texin_ssao, 0));
    highp vec2 f = texcoords * low_size - 0.5;
    highp vec2 base = floor(f);
    highp vec2 frac_part = f - base;
    highp float sum = 0.0;
    highp float weight = 0.0;
    for (int j = 0; j < 2; ++j) {
        for (int i = 0; i < 2; ++i) {
            highp vec2 texel = clamp(base + vec2(float(i), float(j)), vec2(0.0), low_size - 1.0);
            highp vec2 uv = (texel + 0.5) / low_size;
            highp float d_low = gbuffer_position(uv).w;
            highp float bilinear = (i == 0 ? 1.0 - frac_part.x : frac_part.x) *
                                   (j == 0 ? 1.0 - frac_part.y : frac_part.y);
            highp float rel = abs(d_low - dist) / (0.01 * dist + 1.0);
            highp float w = d_low < 0.0 ? 0.0 : (bilinear + 1e-4) / (1.0 + rel * rel);
            sum += texelFetch(texin_ssao, ivec2(texel), 0).r * w;
            weight += w;
        }
    }
    out_ssao = weight < 1e-3 ? texture(texin_ssao, texcoords).r : sum / weight;
}
