// terrain_shading.glsl: the shading of one terrain point, shared by compose (deferred, from the
// G-buffer) and the tile stage in forward shading (FORWARD_SHADING 1, straight from the varyings).
//
//   shade_terrain(albedo, pos_cws, normal, dist, ao, shadow_term)
//     = max(0, atmosphere along the view ray (ATMOSPHERE_TERRAIN_STEPS) over
//              (Blinn-Phong when conf.phong_enabled, else the albedo))
//   The caller mixes the result with the sky by atmosphere_terrain_fade(dist).
// normal must be unit length (compose: the decoded octahedral code; forward: normalised).
// TERRAIN_SHADING_ATMOSPHERE (non-axis, default 1) 0 leaves out the atmosphere: only for
// measuring its cost (bench pipeline); no renderer frame uses it.
//
// Defines read:
//   ATMOSPHERE_TERRAIN_STEPS    int  default 10  even (atmosphere.glsl)
//   TERRAIN_SHADING_ATMOSPHERE  int  default 1   0 benchmark only: no atmosphere
// Includes: ubo/shared_config.glsl, ubo/camera_config.glsl, atmosphere.glsl, lighting.glsl
#pragma once

#include "ubo/shared_config.glsl"
#include "ubo/camera_config.glsl"
#include "atmosphere.glsl"
#include "lighting.glsl"

#ifndef TERRAIN_SHADING_ATMOSPHERE
#define TERRAIN_SHADING_ATMOSPHERE 1
#endif

highp vec3 shade_terrain(highp vec3 albedo, highp vec3 pos_cws, highp vec3 normal, highp float dist,
                         highp float ao, highp float shadow_term) {
    highp vec3 shaded = albedo;
    if (conf.phong_enabled != 0u) shaded = blinn_phong(albedo, pos_cws, normal, ao, shadow_term);
#if TERRAIN_SHADING_ATMOSPHERE != 0
    shaded = calculate_atmospheric_light(camera.position.xyz / 1000.0, pos_cws / dist, dist / 1000.0,
                                         shaded, ATMOSPHERE_TERRAIN_STEPS);
#endif
    return max(vec3(0.0), shaded);
}
