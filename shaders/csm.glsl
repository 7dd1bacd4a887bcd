// csm.glsl: cascaded shadow map lookup for compose (REFERENCE section 7), as the original does it.
//
// Cascade = first i with view depth < cascade_planes[i + 1]; light-space position -> [0, 1];
// slope bias max(0.05 (1 - n.(-sun_dir)), 0.005), made proportional to the distance per cascade
// (dist / (cascade_planes[i + 1] * k), k = 50, 50, 25, 15; k / 10 closer than 500 m);
// 3 x 3 PCF. The term fades to 1 (shadowed) from the middle of the last cascade to its far
// plane, so as coded everything beyond the last plane (100 km) counts as shadowed: the
// original's bug, kept on purpose. There the cascade index is -1 (the 103 overlay hashes that).
// CSM_FAR_FIX 1: the fade goes to 0 (lit) instead, and beyond the last plane the term is 0;
// nothing nearer than the fade's start (55 km view depth with 4 cascades) changes. The fade is
// where the bug shows first: at 88 km a lit slope read 0.73 (tests/renderer/test_effects_shadows.py).
// CSM_HORIZON_FIX 1: with the sun on or below the horizon (sun_light_dir.z >= 0) the term is 1
// everywhere. The map cannot get this right: on a heightfield the ray to such a sun runs under the
// terrain, so the occluder is the terrain's underside, often the receiver's own surface within the
// bias (the plain, a flank's foot), or tiles outside the frame's set (behind the camera): 1.7 % of
// a sun-facing flank stayed lit at -3 deg. Exact for the renderer's flat world (as the ground truth
// and heightfield_shadow.glsl); nothing changes with the sun above the horizon.
// CSM_BIAS_FIX 1 (not the original): the PCF taps compare the map with the receiver's own plane
// (its G-buffer normal, mapped to light space) evaluated at each tap's texel centre, instead of
// one receiver depth for all nine taps, biased by half a texel of that plane's own rise plus four
// texels of a 45 deg slope's (the mesh bends away from the plane); surfaces facing away from the sun (n.l <= 0) are shadowed (their local slope towards
// the sun exceeds its elevation: the ground truth agrees). Why: on a plane lit at elevation e the
// map depth changes by one texel / tan(e) per texel (57 at 1 deg), so the original's taps 1-1.4
// texels away read the plane itself as an occluder: 43 % (5 deg) to 84 % (1 deg) of a flat plane
// reads shadowed (tests/renderer/test_effects_shadows.py).
// Shadow maps: one sampler2D per cascade (compare mode off, depth in .r; the original avoided
// texture arrays for WebGL), GL depth range [-1, 1] -> [0, 1].
// csm_debug_thumbnails: overlay_shadowmaps_enabled draws the maps in the left column.
//
// Uniforms: shadow_map_0 .. shadow_map_<SHADOW_CASCADES - 1> (sampler2D, D32F), plus the UBOs.
// Defines read:
//   SHADOW_CASCADES  int  default 4  1..4 (the UBO holds 4 matrices and 5 planes)
//   CSM_FAR_FIX      int  default 0  0 the original (fades to shadowed, shadowed beyond the last plane), 1 lit
//   CSM_HORIZON_FIX  int  default 0  0 the original (the map decides), 1 sun below the horizon: shadowed
//   CSM_BIAS_FIX     int  default 0  0 the original's bias, 1 receiver-plane bias per tap
// Includes: ubo/camera_config.glsl, ubo/shared_config.glsl, ubo/shadow_config.glsl
#pragma once

#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"
#include "ubo/shadow_config.glsl"

#ifndef SHADOW_CASCADES
#define SHADOW_CASCADES 4
#endif
#if SHADOW_CASCADES < 1 || SHADOW_CASCADES > 4
#error SHADOW_CASCADES must be between 1 and 4
#endif
#ifndef CSM_FAR_FIX
#define CSM_FAR_FIX 0
#endif
#if CSM_FAR_FIX != 0 && CSM_FAR_FIX != 1
#error CSM_FAR_FIX must be 0 or 1
#endif
#ifndef CSM_HORIZON_FIX
#define CSM_HORIZON_FIX 0
#endif
#if CSM_HORIZON_FIX != 0 && CSM_HORIZON_FIX != 1
#error CSM_HORIZON_FIX must be 0 or 1
#endif
#ifndef CSM_BIAS_FIX
#define CSM_BIAS_FIX 0
#endif
#if CSM_BIAS_FIX != 0 && CSM_BIAS_FIX != 1
#error CSM_BIAS_FIX must be 0 or 1
#endif

uniform highp sampler2D shadow_map_0;
#if SHADOW_CASCADES > 1
uniform highp sampler2D shadow_map_1;
#endif
#if SHADOW_CASCADES > 2
uniform highp sampler2D shadow_map_2;
#endif
#if SHADOW_CASCADES > 3
uniform highp sampler2D shadow_map_3;
#endif

highp float csm_sample(int layer, highp vec2 uv) {
#if SHADOW_CASCADES > 1
    if (layer == 1) return texture(shadow_map_1, uv).r;
#endif
#if SHADOW_CASCADES > 2
    if (layer == 2) return texture(shadow_map_2, uv).r;
#endif
#if SHADOW_CASCADES > 3
    if (layer == 3) return texture(shadow_map_3, uv).r;
#endif
    return texture(shadow_map_0, uv).r;
}

highp float csm_falloff(highp float x, highp float from, highp float to) {
    return clamp(1.0 - (x - from) / (to - from), 0.0, 1.0);
}

// 0 lit .. 1 shadowed; layer = the cascade used, -1 beyond the last plane
highp float csm_shadow_term(highp vec3 pos_cws, highp vec3 normal, out int layer) {
    highp float depth_cam = abs((camera.view * vec4(pos_cws, 1.0)).z);
    layer = -1;
    for (int i = 0; i < SHADOW_CASCADES; ++i) {
        if (depth_cam < shadow.cascade_planes[i + 1]) {
            layer = i;
            break;
        }
    }
    highp float last_near = shadow.cascade_planes[SHADOW_CASCADES - 1];
    highp float last_far = shadow.cascade_planes[SHADOW_CASCADES];
    highp float alpha = csm_falloff(depth_cam, last_near + (last_far - last_near) / 2.0, last_far);
#if CSM_HORIZON_FIX == 1
    if (conf.sun_light_dir.z >= 0.0) return 1.0;  // no terrain point sees a sun below the horizon
#endif
#if CSM_FAR_FIX == 1
    if (layer < 0) return 0.0;
#else
    if (layer < 0) return 1.0;
#endif

    highp mat4 light = shadow.light_space_view_proj_matrix[layer];
    highp vec4 pos_ls = light * vec4(pos_cws, 1.0);
    highp vec3 pos_ls_ndc = pos_ls.xyz / pos_ls.w * 0.5 + 0.5;
    highp vec2 texel = 1.0 / shadow.shadowmap_size;
    highp float term = 0.0;
#if CSM_BIAS_FIX == 1
    highp float n_dot_l = dot(normal, -conf.sun_light_dir.xyz);
    if (n_dot_l <= 0.0) return 1.0;  // faces away from the sun
    // the receiver plane in light space (an affine, orthographic map: tangents map by mat3)
    highp vec3 t1 = normalize(cross(normal, abs(normal.z) < 0.9 ? vec3(0.0, 0.0, 1.0) : vec3(1.0, 0.0, 0.0)));
    highp vec3 t2 = cross(normal, t1);
    highp vec3 plane_ls = cross(mat3(light) * t1, mat3(light) * t2);  // NDC scale 0.5 is uniform
    highp vec2 depth_slope = -plane_ls.xy / plane_ls.z;               // d depth / d uv
    // what the plane cannot know: the mesh bends away from it within the taps (the normal is
    // interpolated between the vertices', the faces are flat): 4 texels of a 45 deg slope's rise
    // (the light box's depth per uv at slope 1 is s_z / s_xy) and half a texel of its own slope.
    // 4, not 1: 1 left twice the false shadows against the tiles' exact shadow (bench shadowtruth)
    highp float s_xy = length(vec3(light[0][0], light[1][0], light[2][0]));
    highp float s_z = length(vec3(light[0][2], light[1][2], light[2][2]));
    highp float bias = (0.5 * length(depth_slope) + 4.0 * s_z / s_xy) * max(texel.x, texel.y) + 1e-6;
    highp vec2 size = shadow.shadowmap_size;
    for (int x = -1; x <= 1; ++x) {
        for (int y = -1; y <= 1; ++y) {
            highp vec2 uv = pos_ls_ndc.xy + vec2(float(x), float(y)) * texel;
            highp vec2 centre = (clamp(floor(uv * size), vec2(0.0), size - 1.0) + 0.5) / size;
            highp float receiver = pos_ls_ndc.z + dot(depth_slope, centre - pos_ls_ndc.xy);
            term += (receiver - bias) > csm_sample(layer, centre) ? 1.0 : 0.0;
        }
    }
#else
    highp float bias = max(0.05 * (1.0 - dot(normal, -conf.sun_light_dir.xyz)), 0.005);
    highp float dist = length(pos_cws);
    highp float k = layer == 0 ? 50.0 : layer == 1 ? 50.0 : layer == 2 ? 25.0 : 15.0;
    highp float bias_modifier = k / dist;
    if (dist < 500.0) bias_modifier /= 10.0;
    bias *= 1.0 / (shadow.cascade_planes[layer + 1] * bias_modifier);

    for (int x = -1; x <= 1; ++x) {
        for (int y = -1; y <= 1; ++y) {
            highp float map_depth = csm_sample(layer, pos_ls_ndc.xy + vec2(float(x), float(y)) * texel);
            term += (pos_ls_ndc.z - bias) > map_depth ? 1.0 : 0.0;
        }
    }
#endif
    term /= 9.0;
#if CSM_FAR_FIX == 1
    return mix(term, 0.0, 1.0 - alpha);
#else
    return mix(term, 1.0, 1.0 - alpha);
#endif
}

// overlay_shadowmaps_enabled: the cascades' depth maps stacked in the left column
bool csm_debug_thumbnails(highp vec2 texcoords, out highp float value) {
    value = 0.0;
    highp float size = 1.0 / float(SHADOW_CASCADES);
    if (texcoords.x >= size) return false;
    for (int i = 0; i < SHADOW_CASCADES; ++i) {
        if (texcoords.y < size * float(i + 1)) {
            value = csm_sample(i, (texcoords - vec2(0.0, size * float(i))) / size);
            return true;
        }
    }
    return false;
}
