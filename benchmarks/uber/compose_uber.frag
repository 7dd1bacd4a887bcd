// compose_uber.frag: BENCHMARK ONLY. compose.frag with overlays 100-103, post-shading and
// height lines as run-time branches on shared_config. SSAO and shadows are left out (both
// programs of the comparison run without them): ao = 1, no cascade (index -1).
//
// Uniforms: texin_albedo, texin_position, texin_normal, texin_atmosphere, plus the UBOs.
// Defines read: OCTAHEDRAL_ENCODER, ATMOSPHERE_TERRAIN_STEPS (defaults).
// Includes: precision.glsl, ubo/shared_config.glsl, ubo/camera_config.glsl, encoder.glsl,
//           atmosphere.glsl, lighting.glsl, overlay_steepness.glsl, hashing.glsl,
//           height_lines.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/shared_config.glsl"
#include "ubo/camera_config.glsl"
#include "encoder.glsl"
#include "atmosphere.glsl"
#include "lighting.glsl"
#include "overlay_steepness.glsl"
#include "hashing.glsl"
#include "height_lines.glsl"

uniform lowp sampler2D texin_albedo;
uniform highp sampler2D texin_position;
uniform highp usampler2D texin_normal;
uniform lowp sampler2D texin_atmosphere;

in highp vec2 texcoords;
layout(location = 0) out lowp vec4 out_color;

lowp vec4 compose_overlay(highp uint mode, highp vec3 normal, highp float dist, highp float ao, int shadow_layer) {
    lowp vec4 overlay;
    if (mode == 100u) overlay = vec4(normal * 0.5 + 0.5, 1.0);
    else if (mode == 101u) overlay = overlay_steepness(normal, dist);
    else if (mode == 102u) overlay = vec4(vec3(ao), 1.0);
    else overlay = vec4(color_from_id_hash(shadow_layer < 0 ? 0xFFFFFFFFu : uint(shadow_layer)), 1.0);
    overlay.a *= conf.overlay_strength;
    return overlay;
}

void main() {
    lowp vec3 albedo = texture(texin_albedo, texcoords).rgb;
    highp vec4 pos_dist = texture(texin_position, texcoords);
    highp vec3 pos_cws = pos_dist.xyz;
    highp float dist = pos_dist.w;
    highp float terrain_alpha = dist > 0.0 ? atmosphere_terrain_fade(dist) : 0.0;
    highp vec3 normal = octahedral_decode(texture(texin_normal, texcoords).xy);
    highp float ao = 1.0;
    int shadow_layer = -1;
    highp uint mode = conf.overlay_mode;
    bool overlay_on = mode >= 100u && mode <= 103u;
    highp vec3 shaded = vec3(0.0);
    if (dist > 0.0) {
        highp float shadow_term = 0.0;
        if (overlay_on && conf.overlay_postshading_enabled == 0u) {
            lowp vec4 overlay = compose_overlay(mode, normal, dist, ao, shadow_layer);
            albedo = mix(albedo, overlay.rgb, overlay.a);
        }
        shaded = albedo;
        if (conf.phong_enabled != 0u) shaded = blinn_phong(albedo, pos_cws, normal, ao, shadow_term);
        shaded = calculate_atmospheric_light(camera.position.xyz / 1000.0, pos_cws / dist, dist / 1000.0,
                                             shaded, ATMOSPHERE_TERRAIN_STEPS);
        shaded = max(vec3(0.0), shaded);
    }
    highp vec3 colour = mix(texture(texin_atmosphere, texcoords).rgb, shaded, terrain_alpha);
    if (overlay_on && conf.overlay_postshading_enabled == 1u) {
        lowp vec4 post_overlay = compose_overlay(mode, normal, dist, ao, shadow_layer);
        colour = mix(colour, post_overlay.rgb, post_overlay.a);
    }
    if (conf.height_lines_enabled != 0u) colour = apply_height_lines(colour, pos_cws, normal, dist);
    out_color = vec4(colour, 1.0);
}
