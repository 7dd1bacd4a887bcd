// ssao.frag: the original's screen-space ambient occlusion (REFERENCE section 7), learnopengl
// style in camera-relative world space, into an R8 target.
//
// Per pixel: hemisphere kernel around the decoded normal, rotated by the 4 x 4 noise texture
// (tiled over the screen), radius = dist / 10 + 20, bias = radius / 1000; a sample counts as
// occluded when its own distance >= the G-buffer distance at its projection + bias, weighted by
// the optional range check smoothstep(0, 1, radius / |dist - sample_dist|) (ssao_range_check);
// ao = (1 - occluded / N)^3, faded from 50 km to 65 km towards ssao_falloff_to_value; sky
// pixels get ssao_falloff_to_value. The kernel (N vec3, scaled by lerp(0.1, 1, (i/N)^2)) comes
// from the CPU; SSAO_KERNEL_SIZE replaces the original's runtime ssao_kernel (5..64).
//
// Uniforms: texin_position (RGBA32F), texin_normal (RG16UI), texin_noise (4 x 4, RGB, REPEAT),
//           samples[SSAO_KERNEL_SIZE] (vec3), plus the UBOs. All textures NEAREST.
// Defines read:
//   SSAO_KERNEL_SIZE    int  default 32  1..64 (axis values 8, 16, 32, 64)
//   OCTAHEDRAL_ENCODER  int  default 0   must match the geometry pass (see encoder.glsl)
// Includes: precision.glsl, ubo/camera_config.glsl, ubo/shared_config.glsl, encoder.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"
#include "encoder.glsl"

#ifndef SSAO_KERNEL_SIZE
#define SSAO_KERNEL_SIZE 32
#endif
#if SSAO_KERNEL_SIZE < 1 || SSAO_KERNEL_SIZE > 64
#error SSAO_KERNEL_SIZE must be between 1 and 64
#endif

uniform highp sampler2D texin_position;
uniform highp usampler2D texin_normal;
uniform highp sampler2D texin_noise;
uniform highp vec3 samples[SSAO_KERNEL_SIZE];

in highp vec2 texcoords;
layout(location = 0) out lowp float out_ssao;

highp float ssao_falloff(highp float dist, highp float from, highp float to) {
    return clamp(1.0 - (dist - from) / (to - from), 0.0, 1.0);
}

// camera-relative world position -> texture coordinates (and depth) of the G-buffer
highp vec3 ssao_project(highp vec3 pos_cws) {
    highp vec4 clip = camera.view_proj * vec4(pos_cws, 1.0);
    return clip.xyz / clip.w * 0.5 + 0.5;
}

void main() {
    highp vec4 pos_dist = texture(texin_position, texcoords);
    highp vec3 pos_cws = pos_dist.xyz;
    highp float dist = pos_dist.w;
    if (dist < 0.0) {
        out_ssao = conf.ssao_falloff_to_value;
        return;
    }
    highp vec2 noise_scale = camera.viewport_size / 4.0;
    highp vec3 normal = octahedral_decode(texture(texin_normal, texcoords).xy);
    highp vec3 random_vec = normalize(texture(texin_noise, texcoords * noise_scale).xyz);
    highp float radius = dist / 10.0 + 20.0;
    highp float bias = radius / 1000.0;
    highp float falloff = ssao_falloff(dist, 50000.0, 65000.0);
    highp float occlusion = 0.0;
    if (falloff > 0.01) {
        highp vec3 tangent = normalize(random_vec - normal * dot(random_vec, normal));
        highp vec3 bitangent = cross(normal, tangent);
        highp mat3 tbn = mat3(tangent, bitangent, normal);
        for (int i = 0; i < SSAO_KERNEL_SIZE; ++i) {
            highp vec3 sample_cws = pos_cws + tbn * samples[i] * radius;
            highp float sample_gt_dist = length(sample_cws);
            highp float sample_dist = texture(texin_position, ssao_project(sample_cws).xy).w;
            highp float range_check = 1.0;
            if (conf.ssao_range_check != 0u)
                range_check = smoothstep(0.0, 1.0, radius / abs(dist - sample_dist));
            occlusion += (sample_gt_dist >= sample_dist + bias ? 1.0 : 0.0) * range_check;
        }
        occlusion = 1.0 - occlusion / float(SSAO_KERNEL_SIZE);
    }
    occlusion = occlusion * occlusion * occlusion;
    out_ssao = mix(conf.ssao_falloff_to_value, occlusion, falloff);
}
