// gbuffer_position.glsl: the G-buffer's camera-relative position and distance at a texture
// coordinate, from the RGBA32F target (the original) or reconstructed from the depth buffer.
//
// POSITION_FROM_DEPTH 1 (the compact G-buffer, REFERENCE section 3): the geometry pass ran with
// glClipControl(LOWER_LEFT, ZERO_TO_ONE) and a reverse-Z projection (near -> 1, infinity -> 0)
// into a D32F depth buffer cleared to 0 (sky). Float depth keeps ~24 significant bits near 0,
// which is where reverse-Z puts the far terrain, so view depth = proj[3][2] / (depth + proj[2][2])
// keeps its relative precision out to hundreds of km. The renderer's projection has its far plane
// at infinity (renderer/compact_gbuffer.py): proj[2][2] = 0 and proj[3][2] = near, so clip z is
// near exactly, depth = near / w and this is near / depth, one correctly rounded divide (the
// + 0.0 is exact; the general form also serves a finite-far projection). NDC comes from the
// texel centre (not the raw uv: SSAO samples land anywhere inside a texel, the stored depth
// belongs to its centre).
// Returns xyz = position relative to the camera, w = distance; w = -1 for sky.
//
// Uniforms: texin_position (RGBA32F, POSITION_FROM_DEPTH 0) or texin_depth (D32F, 1), NEAREST.
// Defines read:
//   POSITION_FROM_DEPTH  int  default 0  0 RGBA32F position target, 1 reconstruct from depth
// Includes: ubo/camera_config.glsl
#pragma once

#include "ubo/camera_config.glsl"

#ifndef POSITION_FROM_DEPTH
#define POSITION_FROM_DEPTH 0
#endif
#if POSITION_FROM_DEPTH != 0 && POSITION_FROM_DEPTH != 1
#error POSITION_FROM_DEPTH must be 0 or 1
#endif

#if POSITION_FROM_DEPTH == 1
uniform highp sampler2D texin_depth;

highp vec4 gbuffer_position(highp vec2 uv) {
    highp vec2 size = vec2(textureSize(texin_depth, 0));
    highp vec2 texel = clamp(floor(uv * size), vec2(0.0), size - 1.0);  // SSAO steps leave the frame
    highp float depth = texelFetch(texin_depth, ivec2(texel), 0).r;
    if (depth <= 0.0) return vec4(0.0, 0.0, 0.0, -1.0);
    highp float view_depth = camera.proj[3][2] / (depth + camera.proj[2][2]);
    highp vec2 ndc = (texel + 0.5) / size * 2.0 - 1.0;
    highp vec3 view = vec3(ndc.x / camera.proj[0][0], ndc.y / camera.proj[1][1], -1.0) * view_depth;
    highp vec3 pos = mat3(camera.inv_view) * view;
    return vec4(pos, length(pos));
}
#else
uniform highp sampler2D texin_position;

highp vec4 gbuffer_position(highp vec2 uv) {
    return texture(texin_position, uv);
}
#endif
