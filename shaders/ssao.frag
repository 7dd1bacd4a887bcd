// ssao.frag: screen-space ambient occlusion into an R8 target (REFERENCE section 7), the
// original plus the report's faster variants (section 4.2), each a variant axis.
//
// SSAO_METHOD 0, the original (learnopengl style, camera-relative world space): hemisphere
// kernel around the decoded normal, rotated by the 4 x 4 noise texture (tiled over the target),
// radius = dist / 10 + 20, bias = radius / 1000; a sample counts as occluded when its own
// distance >= the G-buffer distance at its projection + bias, weighted by the optional range
// check smoothstep(0, 1, radius / |dist - sample_dist|) (ssao_range_check);
// ao = (1 - occluded / N)^3. The kernel (N vec3, scaled by lerp(0.1, 1, (i/N)^2)) comes from
// the CPU; SSAO_KERNEL_SIZE replaces the original's runtime ssao_kernel (5..64).
// SSAO_SAMPLE_FALLOFF 1 (method 0): every 2^k-th kernel sample only, k = clamp(log2(dist / 2 km),
// 0, 3): full count below 4 km, 1/8 beyond 16 km (distant AO matters less, McGuire 2011).
// SSAO_SAMPLE_GUARD 1 (method 0; not the original): samples behind the camera or off screen are
// skipped (not counted), samples whose ray meets sky count as unoccluded, and a sample counts as
// occluded only if it also lies below the tangent plane of the G-buffer point at its texel (one
// texel covers a long footprint at grazing angles, so the texel-centre distance alone calls
// samples just above a plane occluded). On a flat plane the original darkens to 0.03 within
// 20 m of a low camera (behind/off-screen/sky samples) and to ~0.5 next to the horizon line
// (texel footprint); tests/renderer/test_effects_hard_cases.py. One more fetch per sample.
// SSAO_METHOD 1, horizon slices (GTAO-style, but slices about world up since the scene is a
// heightfield): SSAO_HORIZON_DIRECTIONS azimuths (rotated per pixel by the noise), each marched
// in N / directions steps to the radius; the G-buffer point at each step's projection raises
// the slice's horizon if it lies inside the radius ball; visibility = the cosine-weighted sky
// above max(horizon, tangent plane) per slice (the CPU ground truth's integral,
// renderer/groundtruth.py), normalised by the unoccluded sum. Not cubed: it estimates the
// ground truth's quantity directly.
// SSAO_HORIZON_REFINE 1 (method 1): around each slice's best step, two more levels of two
// fetches (+-step/4, then +-step/8 about the better one): 4 more per direction. Why: behind a
// sharp rim the tangent peaks at the rim and a step lands up to a whole step past it; on a
// canyon with 84 deg walls 8 steps read the floor 0.044-0.049 too open on average, refined
// 0.007-0.010 (tests/renderer/test_effects_hard_cases.py).
// Both: faded from 50 km to 65 km towards ssao_falloff_to_value; sky gets that value.
// SSAO_RESOLUTION 2: drawn into a half-size target (ssao_upsample.frag brings it back); only
// the noise tiling depends on it.
//
// Uniforms: texin_position or texin_depth (gbuffer_position.glsl), texin_normal (RG16UI),
//           texin_noise (4 x 4, RGB, REPEAT), samples[SSAO_KERNEL_SIZE] (vec3, method 0),
//           plus the UBOs. All textures NEAREST.
// Defines read:
//   SSAO_KERNEL_SIZE     int  default 32  1..64 (axis values 8, 16, 32, 64): samples per pixel
//   SSAO_METHOD          int  default 0   0 kernel (original), 1 horizon slices
//   SSAO_SAMPLE_FALLOFF  int  default 0   0, 1 (read with SSAO_METHOD 0)
//   SSAO_SAMPLE_GUARD    int  default 0   0 the original's test, 1 guarded (read with SSAO_METHOD 0)
//   SSAO_RESOLUTION      int  default 1   1 full, 2 half
//   POSITION_FROM_DEPTH  int  default 0   see gbuffer_position.glsl
//   OCTAHEDRAL_ENCODER   int  default 0   must match the geometry pass (see encoder.glsl)
//   SSAO_HORIZON_REFINE  int  default 0   0, 1 (read with SSAO_METHOD 1)
//   SSAO_HORIZON_DIRECTIONS  int  default 4  (not an axis)
// Includes: precision.glsl, ubo/camera_config.glsl, ubo/shared_config.glsl, encoder.glsl,
//           gbuffer_position.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"
#include "encoder.glsl"
#include "gbuffer_position.glsl"

#ifndef SSAO_KERNEL_SIZE
#define SSAO_KERNEL_SIZE 32
#endif
#if SSAO_KERNEL_SIZE < 1 || SSAO_KERNEL_SIZE > 64
#error SSAO_KERNEL_SIZE must be between 1 and 64
#endif

#ifndef SSAO_METHOD
#define SSAO_METHOD 0
#endif
#if SSAO_METHOD != 0 && SSAO_METHOD != 1
#error SSAO_METHOD must be 0 (kernel) or 1 (horizon slices)
#endif
#ifndef SSAO_RESOLUTION
#define SSAO_RESOLUTION 1
#endif
#if SSAO_RESOLUTION != 1 && SSAO_RESOLUTION != 2
#error SSAO_RESOLUTION must be 1 (full) or 2 (half)
#endif

uniform highp usampler2D texin_normal;
uniform highp sampler2D texin_noise;
#if SSAO_METHOD == 0
uniform highp vec3 samples[SSAO_KERNEL_SIZE];
#ifndef SSAO_SAMPLE_FALLOFF
#define SSAO_SAMPLE_FALLOFF 0
#endif
#if SSAO_SAMPLE_FALLOFF != 0 && SSAO_SAMPLE_FALLOFF != 1
#error SSAO_SAMPLE_FALLOFF must be 0 or 1
#endif
#ifndef SSAO_SAMPLE_GUARD
#define SSAO_SAMPLE_GUARD 0
#endif
#if SSAO_SAMPLE_GUARD != 0 && SSAO_SAMPLE_GUARD != 1
#error SSAO_SAMPLE_GUARD must be 0 or 1
#endif
#else
#ifndef SSAO_HORIZON_DIRECTIONS
#define SSAO_HORIZON_DIRECTIONS 4
#endif
#ifndef SSAO_HORIZON_REFINE
#define SSAO_HORIZON_REFINE 0
#endif
#if SSAO_HORIZON_REFINE != 0 && SSAO_HORIZON_REFINE != 1
#error SSAO_HORIZON_REFINE must be 0 or 1
#endif
#if SSAO_HORIZON_DIRECTIONS < 1 || SSAO_HORIZON_DIRECTIONS > SSAO_KERNEL_SIZE
#error SSAO_HORIZON_DIRECTIONS must be between 1 and SSAO_KERNEL_SIZE
#endif
#endif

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

#if SSAO_METHOD == 0
highp float ssao_kernel(highp vec3 pos_cws, highp float dist, highp vec3 normal, highp vec3 random_vec,
                        highp float radius) {
    highp float bias = radius / 1000.0;
    highp vec3 tangent = normalize(random_vec - normal * dot(random_vec, normal));
    highp vec3 bitangent = cross(normal, tangent);
    highp mat3 tbn = mat3(tangent, bitangent, normal);
#if SSAO_SAMPLE_FALLOFF == 1
    int stride = 1 << int(clamp(floor(log2(max(dist, 1.0) / 2000.0)), 0.0, 3.0));
#else
    const int stride = 1;
#endif
    highp float occlusion = 0.0;
    highp float taken = 0.0;
    for (int i = 0; i < SSAO_KERNEL_SIZE; i += stride) {
        highp vec3 sample_cws = pos_cws + tbn * samples[i] * radius;
        highp float sample_gt_dist = length(sample_cws);
#if SSAO_SAMPLE_GUARD == 1
        // behind the camera or off screen: the G-buffer knows nothing there, the sample is skipped
        highp vec4 clip = camera.view_proj * vec4(sample_cws, 1.0);
        if (clip.w <= 0.0 || any(greaterThan(abs(clip.xy), vec2(clip.w)))) continue;
        highp vec2 sample_uv = clip.xy / clip.w * 0.5 + 0.5;
        highp vec4 hit = gbuffer_position(sample_uv);
        taken += 1.0;
        if (hit.w < 0.0) continue;  // its ray meets no terrain: open sky, unoccluded
        highp float sample_dist = hit.w;
        // a texel stands for a whole footprint (long at grazing angles): occluded only if the
        // sample also lies below the tangent plane of the point that texel stores
        highp vec3 hit_normal = octahedral_decode(texture(texin_normal, sample_uv).xy);
        bool below = dot(sample_cws - hit.xyz, hit_normal) < -bias;
#else
        highp float sample_dist = gbuffer_position(ssao_project(sample_cws).xy).w;
        const bool below = true;
        taken += 1.0;
#endif
        highp float range_check = 1.0;
        if (conf.ssao_range_check != 0u)
            range_check = smoothstep(0.0, 1.0, radius / abs(dist - sample_dist));
        occlusion += (sample_gt_dist >= sample_dist + bias && below ? 1.0 : 0.0) * range_check;
    }
    occlusion = taken > 0.0 ? 1.0 - occlusion / taken : 1.0;
    return occlusion * occlusion * occlusion;
}
#else
// int over elevations e..pi/2 of (a cos e' + b sin e') cos e': one slice's cosine-weighted sky
highp float ssao_slice(highp float a, highp float b, highp float e) {
    return a * (0.25 * 3.14159265 - 0.5 * e - 0.25 * sin(2.0 * e)) + 0.5 * b * cos(e) * cos(e);
}

// the elevation tangent of the G-buffer point seen at slice distance t; -1e6 if none counts
highp float ssao_horizon_tangent(highp vec3 pos_cws, highp vec2 dir, highp float t, highp float radius) {
    highp vec4 hit = gbuffer_position(ssao_project(pos_cws + vec3(dir * t, 0.0)).xy);
    highp vec3 v = hit.xyz - pos_cws;
    highp float horizontal = length(v.xy);
    if (hit.w > 0.0 && horizontal > radius * 1e-3 && dot(v, v) < radius * radius) return v.z / horizontal;
    return -1e6;
}

highp float ssao_horizon(highp vec3 pos_cws, highp vec3 normal, highp vec3 random_vec, highp float radius) {
    const int steps = SSAO_KERNEL_SIZE / SSAO_HORIZON_DIRECTIONS;
    highp float step_len = radius / float(steps);
    highp float rotation = atan(random_vec.y, random_vec.x);
    highp float visible = 0.0;
    highp float open_sky = 0.0;
    for (int d = 0; d < SSAO_HORIZON_DIRECTIONS; ++d) {
        highp float phi = rotation + 6.28318531 * float(d) / float(SSAO_HORIZON_DIRECTIONS);
        highp vec2 dir = vec2(sin(phi), cos(phi));
        highp float max_tan = -1e6;
        highp float best_t = 0.5 * step_len;
        for (int s = 0; s < steps; ++s) {
            highp float t = (float(s) + 0.5) * step_len;
            highp float tangent = ssao_horizon_tangent(pos_cws, dir, t, radius);
            if (tangent > max_tan) {
                max_tan = tangent;
                best_t = t;
            }
        }
#if SSAO_HORIZON_REFINE == 1
        // the horizon peaks at a rim (a kink): the step past it sees the rim's top from further
        // away, tangent H / (t_rim + delta); halving the bracket twice leaves delta <= step / 8
        for (int level = 1; level <= 2; ++level) {
            highp float offset = step_len / float(2 << level);
            highp float centre = best_t;
            for (int side = -1; side <= 1; side += 2) {
                highp float t = clamp(centre + float(side) * offset, 0.0, radius);
                highp float tangent = ssao_horizon_tangent(pos_cws, dir, t, radius);
                if (tangent > max_tan) {
                    max_tan = tangent;
                    best_t = t;
                }
            }
        }
#endif
        highp float a = dot(normal.xy, dir);
        highp float b = normal.z;
        highp float tangent_plane = -atan(a, b);
        highp float horizon = max_tan > -1e5 ? atan(max_tan) : -1.5707963;
        visible += ssao_slice(a, b, max(horizon, tangent_plane));
        open_sky += ssao_slice(a, b, tangent_plane);
    }
    return open_sky > 0.0 ? clamp(visible / open_sky, 0.0, 1.0) : 0.0;
}
#endif

void main() {
    highp vec4 pos_dist = gbuffer_position(texcoords);
    highp vec3 pos_cws = pos_dist.xyz;
    highp float dist = pos_dist.w;
    if (dist < 0.0) {
        out_ssao = conf.ssao_falloff_to_value;
        return;
    }
    highp vec2 noise_scale = camera.viewport_size / (4.0 * float(SSAO_RESOLUTION));
    highp vec3 normal = octahedral_decode(texture(texin_normal, texcoords).xy);
    highp vec3 random_vec = normalize(texture(texin_noise, texcoords * noise_scale).xyz);
    highp float radius = dist / 10.0 + 20.0;
    highp float falloff = ssao_falloff(dist, 50000.0, 65000.0);
    highp float ao = 0.0;
    if (falloff > 0.01) {
#if SSAO_METHOD == 0
        ao = ssao_kernel(pos_cws, dist, normal, random_vec, radius);
#else
        ao = ssao_horizon(pos_cws, normal, random_vec, radius);
#endif
    }
    out_ssao = mix(conf.ssao_falloff_to_value, ao, falloff);
}
