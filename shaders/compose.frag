// compose.frag: deferred lighting: G-buffer -> final colour (REFERENCE sections 3-7).
//
// Per terrain pixel (position.w > 0): decode the normal, ambient occlusion from the SSAO buffer
// (SSAO_ENABLED), shadow term from the cascades (CSM_ENABLED) or from ray marching the height
// tiles (SHADOW_RAYMARCH, heightfield_shadow.glsl), the compose overlay mixed into
// the albedo (OVERLAY_MODE 100-103 with OVERLAY_POSTSHADING 0), Blinn-Phong when phong_enabled,
// the atmosphere along the view ray (ATMOSPHERE_TERRAIN_STEPS), max(0, colour). Then the pixel
// is mixed with the sky buffer by the 300-600 km fade: sky pixels (w < 0) take the sky.
// After that: the overlay when OVERLAY_POSTSHADING 1 (on every pixel, sky included, as in the
// original), the shadow map thumbnails (overlay_shadowmaps_enabled), the height lines.
// FORWARD_SHADING 1 (the forward pipeline; only with SSAO, shadows, height lines, compose overlays
// and the compact G-buffer off): compose is the background pass and writes the sky buffer only;
// the tile stage shades (terrain_shading.glsl, the same code as here) and draws over it.
// Overlays: 100 decoded normal * 0.5 + 0.5, 101 steepness colours, 102 the SSAO value (1 without
// SSAO), 103 hash of the cascade index (0xFFFFFFFF without a cascade); alpha * overlay_strength.
// shadow_readout != 0 (debug, RenderSettings.shadow_readout): the output is (shadow term, shadow
// term, 1) on terrain and 0 on the sky, after everything else (0 lit .. 1 shadowed, 0 without shadows).
//
// Position and distance come from gbuffer_position.glsl (RGBA32F target or reverse-Z depth).
// Uniforms: texin_albedo (RGB8), texin_position (RGBA32F) or texin_depth, texin_normal (RG16UI),
//           texin_atmosphere (1 x H), texin_ssao (R8, SSAO_ENABLED), shadow_map_* (CSM_ENABLED,
//           see csm.glsl), texin_heightmap + heightmap_* (SHADOW_RAYMARCH), shadow_readout (int),
//           plus the UBOs.
//           G-buffer textures NEAREST.
// Defines read:
//   OVERLAY_MODE         int  default 0  acts on 100-103 (see overlay_modes.glsl)
//   OVERLAY_POSTSHADING  int  default 0  0 before lighting, 1 after; read only with OVERLAY_MODE >= 100
//   SSAO_ENABLED         int  default 0  0, 1
//   CSM_ENABLED          int  default 0  0, 1
//   SHADOW_CASCADES      int  default 4  1..4; read only with CSM_ENABLED 1 (csm.glsl)
//   CSM_FAR_FIX          int  default 0  read only with CSM_ENABLED 1 (csm.glsl)
//   CSM_HORIZON_FIX      int  default 0  read only with CSM_ENABLED 1 (csm.glsl)
//   CSM_BIAS_FIX         int  default 0  read only with CSM_ENABLED 1 (csm.glsl)
//   SHADOW_RAYMARCH      int  default 0  0, 1; 1 replaces the cascades (CSM_ENABLED ignored)
//   SHADOW_RAY_STEPS     int  default 64 read only with SHADOW_RAYMARCH 1
//   POSITION_FROM_DEPTH  int  default 0  see gbuffer_position.glsl
//   HEIGHT_LINES         int  default 0  0 off, 1 the original's, 2 true metres (height_lines.glsl)
//   OCTAHEDRAL_ENCODER   int  default 0  must match the geometry pass (encoder.glsl)
//   ATMOSPHERE_TERRAIN_STEPS  int  default 10  even (atmosphere.glsl)
//   FORWARD_SHADING      int  default 0  1: sky background only (see above); read only where its
//                                        constraint holds (programs.toml)
// Includes: precision.glsl, overlay_modes.glsl, ubo/shared_config.glsl, ubo/camera_config.glsl,
//           encoder.glsl, terrain_shading.glsl (atmosphere.glsl, lighting.glsl),
//           gbuffer_position.glsl; csm.glsl
//           (CSM_ENABLED), heightfield_shadow.glsl (SHADOW_RAYMARCH),
//           overlay_steepness.glsl (101), hashing.glsl (103), height_lines.glsl (HEIGHT_LINES)
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "overlay_modes.glsl"
#include "ubo/shared_config.glsl"
#include "ubo/camera_config.glsl"
#include "encoder.glsl"
#include "terrain_shading.glsl"
#include "gbuffer_position.glsl"

#ifndef SSAO_ENABLED
#define SSAO_ENABLED 0
#endif
#if SSAO_ENABLED != 0 && SSAO_ENABLED != 1
#error SSAO_ENABLED must be 0 or 1
#endif
#ifndef CSM_ENABLED
#define CSM_ENABLED 0
#endif
#if CSM_ENABLED != 0 && CSM_ENABLED != 1
#error CSM_ENABLED must be 0 or 1
#endif
#ifndef HEIGHT_LINES
#define HEIGHT_LINES 0
#endif
#if HEIGHT_LINES < 0 || HEIGHT_LINES > 2
#error HEIGHT_LINES must be 0, 1 or 2
#endif

#ifndef SHADOW_RAYMARCH
#define SHADOW_RAYMARCH 0
#endif
#if SHADOW_RAYMARCH != 0 && SHADOW_RAYMARCH != 1
#error SHADOW_RAYMARCH must be 0 or 1
#endif
#if CSM_ENABLED == 1 && SHADOW_RAYMARCH == 0
#include "csm.glsl"
#endif
#if SHADOW_RAYMARCH == 1
#include "heightfield_shadow.glsl"
#endif
#if HEIGHT_LINES != 0
#include "height_lines.glsl"
#endif
#ifndef FORWARD_SHADING
#define FORWARD_SHADING 0
#endif
#if FORWARD_SHADING != 0 && FORWARD_SHADING != 1
#error FORWARD_SHADING must be 0 (deferred) or 1 (forward)
#endif
// the axis's constraint, tested here too: where it fails the axis must change nothing
#if FORWARD_SHADING == 1 && SSAO_ENABLED == 0 && CSM_ENABLED == 0 && SHADOW_RAYMARCH == 0 && \
    POSITION_FROM_DEPTH == 0 && HEIGHT_LINES == 0 && OVERLAY_MODE < 100
#define COMPOSE_SKY_ONLY 1
#else
#define COMPOSE_SKY_ONLY 0
#endif

uniform lowp sampler2D texin_albedo;
uniform highp usampler2D texin_normal;
uniform lowp sampler2D texin_atmosphere;
uniform int shadow_readout;
#if SSAO_ENABLED == 1
uniform lowp sampler2D texin_ssao;
#endif

in highp vec2 texcoords;
layout(location = 0) out lowp vec4 out_color;

#if OVERLAY_MODE >= 100
#ifndef OVERLAY_POSTSHADING
#define OVERLAY_POSTSHADING 0
#endif
#if OVERLAY_POSTSHADING != 0 && OVERLAY_POSTSHADING != 1
#error OVERLAY_POSTSHADING must be 0 or 1
#endif
#if OVERLAY_MODE == 101
#include "overlay_steepness.glsl"
#elif OVERLAY_MODE == 103
#include "hashing.glsl"
#endif

// rgb colour, a = mix weight (overlay_strength applied)
lowp vec4 compose_overlay(highp vec3 normal, highp float dist, highp float ao, int shadow_layer) {
#if OVERLAY_MODE == 100
    lowp vec4 overlay = vec4(normal * 0.5 + 0.5, 1.0);
#elif OVERLAY_MODE == 101
    lowp vec4 overlay = overlay_steepness(normal, dist);
#elif OVERLAY_MODE == 102
    lowp vec4 overlay = vec4(vec3(ao), 1.0);
#else
    lowp vec4 overlay = vec4(color_from_id_hash(shadow_layer < 0 ? 0xFFFFFFFFu : uint(shadow_layer)), 1.0);
#endif
    overlay.a *= conf.overlay_strength;
    return overlay;
}
#endif

void main() {
#if COMPOSE_SKY_ONLY == 1
    out_color = vec4(texture(texin_atmosphere, texcoords).rgb, 1.0);  // forward: the tiles follow
#else
    lowp vec3 albedo = texture(texin_albedo, texcoords).rgb;
    highp vec4 pos_dist = gbuffer_position(texcoords);
    highp vec3 pos_cws = pos_dist.xyz;
    highp float dist = pos_dist.w;  // negative: sky
    highp float terrain_alpha = dist > 0.0 ? atmosphere_terrain_fade(dist) : 0.0;
    highp vec3 normal = octahedral_decode(texture(texin_normal, texcoords).xy);

    highp float ao = 1.0;
#if SSAO_ENABLED == 1
    ao = texture(texin_ssao, texcoords).r;
#endif
    int shadow_layer = -1;
    highp vec3 shaded = vec3(0.0);
    highp float shadow_term = 0.0;
    if (dist > 0.0) {
#if CSM_ENABLED == 1 && SHADOW_RAYMARCH == 0
        shadow_term = csm_shadow_term(pos_cws, normal, shadow_layer);
#endif
#if SHADOW_RAYMARCH == 1
        shadow_term = heightfield_shadow_term(pos_cws);
#endif
#if OVERLAY_MODE >= 100
#if OVERLAY_POSTSHADING == 0
        lowp vec4 overlay = compose_overlay(normal, dist, ao, shadow_layer);
        albedo = mix(albedo, overlay.rgb, overlay.a);
#endif
#endif
        shaded = shade_terrain(albedo, pos_cws, normal, dist, ao, shadow_term);
    }
    highp vec3 colour = mix(texture(texin_atmosphere, texcoords).rgb, shaded, terrain_alpha);

#if OVERLAY_MODE >= 100
#if OVERLAY_POSTSHADING == 1
    lowp vec4 post_overlay = compose_overlay(normal, dist, ao, shadow_layer);
    colour = mix(colour, post_overlay.rgb, post_overlay.a);
#endif
#endif
#if CSM_ENABLED == 1 && SHADOW_RAYMARCH == 0
    highp float thumbnail;
    if (conf.overlay_shadowmaps_enabled != 0u && csm_debug_thumbnails(texcoords, thumbnail))
        colour = vec3(thumbnail);
#endif
#if HEIGHT_LINES != 0
    colour = apply_height_lines(colour, pos_cws, normal, dist);
#endif
    out_color = vec4(colour, 1.0);
    if (shadow_readout != 0) out_color = dist > 0.0 ? vec4(shadow_term, shadow_term, 1.0, 1.0) : vec4(0.0);
#endif
}
