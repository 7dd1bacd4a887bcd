// heightfield_shadow.glsl: cast shadows by ray marching a heightmap of the drawn height tiles
// towards the sun, in the compose pass (report section 4.3): no shadow-map pass at all.
//
// The CPU (renderer/shadowing.py) resamples the frame's tiles, finest zoom on top, into one
// N x N R32F grid of camera-relative world z over heightmap_bounds. Per pixel: snap the point
// onto the heightmap (as the CPU ground truth does, so mesh LOD and the grid's resolution do
// not shadow a point by itself), then step along -sun_light_dir with horizontal steps of one
// cell growing by 4 % of the distance covered, SHADOW_RAY_STEPS of them: shadowed (1) as soon
// as the bilinear height is above the ray, lit (0) once the ray is above heightmap_max_z or
// leaves the grid. A sun below the horizon shadows everything (as the ground truth).
//
// Uniforms: texin_heightmap (R32F, NEAREST: bilinear by hand, ES has no float filtering),
//           heightmap_bounds (xmin, ymin, xmax, ymax relative to the camera, metres),
//           heightmap_max_z (highest camera-relative z in the grid), plus the UBOs.
// Defines read:
//   SHADOW_RAY_STEPS  int  default 64  8..512 steps per ray (axis values 32, 64, 128)
// Includes: ubo/shared_config.glsl
#pragma once

#include "ubo/shared_config.glsl"

#ifndef SHADOW_RAY_STEPS
#define SHADOW_RAY_STEPS 64
#endif
#if SHADOW_RAY_STEPS < 8 || SHADOW_RAY_STEPS > 512
#error SHADOW_RAY_STEPS must be between 8 and 512
#endif

uniform highp sampler2D texin_heightmap;
uniform highp vec4 heightmap_bounds;
uniform highp float heightmap_max_z;

// bilinear height at a camera-relative xy (row 0 = north = ymax, as the tiles)
highp float heightmap_sample(highp vec2 xy) {
    highp vec2 size = vec2(textureSize(texin_heightmap, 0));
    highp vec2 g = vec2((xy.x - heightmap_bounds.x) / (heightmap_bounds.z - heightmap_bounds.x),
                        (heightmap_bounds.w - xy.y) / (heightmap_bounds.w - heightmap_bounds.y)) * (size - 1.0);
    g = clamp(g, vec2(0.0), size - 1.0);
    highp vec2 i0 = min(floor(g), size - 2.0);
    highp vec2 f = g - i0;
    ivec2 c = ivec2(i0);
    highp float h00 = texelFetch(texin_heightmap, c, 0).r;
    highp float h10 = texelFetch(texin_heightmap, c + ivec2(1, 0), 0).r;
    highp float h01 = texelFetch(texin_heightmap, c + ivec2(0, 1), 0).r;
    highp float h11 = texelFetch(texin_heightmap, c + ivec2(1, 1), 0).r;
    return mix(mix(h00, h10, f.x), mix(h01, h11, f.x), f.y);
}

// 0 lit .. 1 shadowed
highp float heightfield_shadow_term(highp vec3 pos_cws) {
    highp vec3 to_sun = -conf.sun_light_dir.xyz;
    if (to_sun.z <= 0.0) return 1.0;
    highp float horizontal = length(to_sun.xy);
    if (horizontal < 1e-6) return 0.0;  // sun at the zenith: nothing casts
    highp vec3 ray = to_sun / horizontal;  // per metre of horizontal travel
    highp vec2 size = vec2(textureSize(texin_heightmap, 0));
    highp float cell = (heightmap_bounds.z - heightmap_bounds.x) / (size.x - 1.0);
    highp vec3 origin = vec3(pos_cws.xy, heightmap_sample(pos_cws.xy));
    highp float bias = 1e-4 * cell;
    highp float t = cell;
    for (int i = 0; i < SHADOW_RAY_STEPS; ++i) {
        highp vec3 q = origin + ray * t;
        if (q.z > heightmap_max_z) return 0.0;
        if (any(lessThan(q.xy, heightmap_bounds.xy)) || any(greaterThan(q.xy, heightmap_bounds.zw))) return 0.0;
        if (heightmap_sample(q.xy) > q.z + bias) return 1.0;
        t += max(cell, 0.04 * t);
    }
    return 0.0;
}
