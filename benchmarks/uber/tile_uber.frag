// tile_uber.frag: BENCHMARK ONLY. tile.frag with the normal mode and the overlays 1-5 as
// run-time branches on shared_config; writes the same G-buffer. Curtain mode 1 only.
//
// Uniforms: ortho_texture, tile_id (uvec3), plus the UBOs.
// Defines read: OCTAHEDRAL_ENCODER (encoder.glsl; must match compose).
// Includes: precision.glsl, ubo/shared_config.glsl, encoder.glsl, hashing.glsl

#include "precision.glsl"
#include "ubo/shared_config.glsl"
#include "encoder.glsl"
#include "hashing.glsl"

uniform lowp sampler2D ortho_texture;
uniform highp uvec3 tile_id;

in highp vec3 var_pos_cws;
in highp vec2 var_uv;
in highp vec3 var_normal;
flat in lowp vec3 vertex_color;

layout(location = 0) out lowp vec3 texout_albedo;
layout(location = 1) out highp vec4 texout_position;
layout(location = 2) out highp uvec2 texout_normal;
layout(location = 3) out highp uint texout_depth;

void main() {
    highp float dist = length(var_pos_cws);
    texout_position = vec4(var_pos_cws, dist);
    texout_depth = distance_encode_log32(dist);

    highp vec3 normal;
    if (conf.normal_mode == 1u) normal = var_normal;
    else normal = normalize(cross(dFdx(var_pos_cws), dFdy(var_pos_cws)));
    texout_normal = octahedral_encode(normal);

    lowp vec3 albedo = mix(texture(ortho_texture, var_uv).rgb, conf.material_color.rgb, conf.material_color.a);
    highp uint mode = conf.overlay_mode;
    if (mode >= 1u && mode <= 5u) {
        lowp vec3 overlay_color;
        if (mode == 1u) overlay_color = normal * 0.5 + 0.5;
        else if (mode == 2u) overlay_color = color_from_id_hash(tile_id.x + tile_id.y);
        else if (mode == 3u) overlay_color = color_from_id_hash(tile_id.z);
        else overlay_color = vertex_color;
        albedo = mix(albedo, overlay_color, conf.overlay_strength);
    }
    if (conf.wireframe_mode == 2u) albedo = vec3(1.0);
    texout_albedo = albedo;
}
