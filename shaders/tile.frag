// tile.frag: geometry pass, fragment stage: writes the original G-buffer (REFERENCE section 3).
//
//   location 0  RGB8     albedo = mix(ortho.rgb, material_color.rgb, material_color.a), then
//                        the tile-stage overlay mixed in by overlay_strength
//   location 1  RGBA32F  xyz camera-relative position, w distance (the clear value w = -1 is sky)
//   location 2  RG16UI   octahedral normal (encoder.glsl, OCTAHEDRAL_ENCODER)
//   location 3  R32UI    log distance for CPU read-back: uint(log(d) / 13 * 4294967295)
// Overlays here (OVERLAY_MODE): 1 normal * 0.5 + 0.5, 2 hash of tile x + y, 3 hash of the zoom,
// 4 hash of the provoking vertex id (flat), 5 raw height bytes of the provoking vertex;
// any other value leaves the albedo alone (100-103 belong to compose).
// Curtains (CURTAIN_MODE): 2 paints curtain fragments red (no overlay), 3 discards every
// non-curtain fragment. The original returned early in mode 2 and for wireframe_mode 2
// (white) without writing the other targets; here they are always written.
//
// Uniforms: ortho_texture (sampler2D, 256 x 256 RGB, v = 0 is the north edge),
//           tile_id (uvec3: x, y (TMS), zoom), plus the UBOs.
// Defines read:
//   NORMAL_MODE         int  default 1  0 per fragment normalize(cross(dFdx(p), dFdy(p))), 1 per vertex
//   CURTAIN_MODE        int  default 1  0 off, 1 normal, 2 highlight, 3 hide non-curtain
//   OVERLAY_MODE        int  default 0  tested for 1-5 (see overlay_modes.glsl)
//   OCTAHEDRAL_ENCODER  int  default 0  0 original, 1 correct (see encoder.glsl)
//   DISTANCE_ENCODING   int  default 0  read-back code in location 3: 0 the original's log32
//                                       (1 .. e^13 units only), 1 the float32 bits (no limit)
// Includes: precision.glsl, overlay_modes.glsl, ubo/shared_config.glsl, encoder.glsl,
//           hashing.glsl (OVERLAY_MODE 2, 3 only)

#include "precision.glsl"
#include "overlay_modes.glsl"
#include "ubo/shared_config.glsl"
#include "encoder.glsl"

#ifndef NORMAL_MODE
#define NORMAL_MODE 1
#endif
#if NORMAL_MODE != 0 && NORMAL_MODE != 1
#error NORMAL_MODE must be 0 (per fragment) or 1 (per vertex)
#endif
#ifndef CURTAIN_MODE
#define CURTAIN_MODE 1
#endif
#ifndef DISTANCE_ENCODING
#define DISTANCE_ENCODING 0
#endif
#if DISTANCE_ENCODING != 0 && DISTANCE_ENCODING != 1
#error DISTANCE_ENCODING must be 0 (log32, the original) or 1 (float32 bits)
#endif
#if CURTAIN_MODE < 0 || CURTAIN_MODE > 3
#error CURTAIN_MODE must be 0 (off), 1 (normal), 2 (highlight) or 3 (hide non-curtain)
#endif

uniform lowp sampler2D ortho_texture;

in highp vec3 var_pos_cws;
in highp vec2 var_uv;
#if NORMAL_MODE == 1
in highp vec3 var_normal;
#endif
#if CURTAIN_MODE >= 2
in lowp float is_curtain;
#endif
#if OVERLAY_MODE == 2 || OVERLAY_MODE == 3
#include "hashing.glsl"
uniform highp uvec3 tile_id;
#elif OVERLAY_MODE == 4 || OVERLAY_MODE == 5
flat in lowp vec3 vertex_color;
#endif

layout(location = 0) out lowp vec3 texout_albedo;
layout(location = 1) out highp vec4 texout_position;
layout(location = 2) out highp uvec2 texout_normal;
layout(location = 3) out highp uint texout_depth;

void main() {
#if CURTAIN_MODE == 3
    if (is_curtain == 0.0) discard;
#endif
    highp float dist = length(var_pos_cws);
    texout_position = vec4(var_pos_cws, dist);
#if DISTANCE_ENCODING == 1
    texout_depth = floatBitsToUint(dist);  // exact float32 distance; 0u (the clear value) is sky
#else
    texout_depth = distance_encode_log32(dist);
#endif

#if NORMAL_MODE == 1
    highp vec3 normal = var_normal;  // not renormalised, as in the original
#else
    highp vec3 normal = normalize(cross(dFdx(var_pos_cws), dFdy(var_pos_cws)));
#endif
    texout_normal = octahedral_encode(normal);

    lowp vec3 albedo = mix(texture(ortho_texture, var_uv).rgb, conf.material_color.rgb, conf.material_color.a);

#if OVERLAY_MODE >= 1 && OVERLAY_MODE <= 5
#if OVERLAY_MODE == 1
    lowp vec3 overlay_color = normal * 0.5 + 0.5;
#elif OVERLAY_MODE == 2
    lowp vec3 overlay_color = color_from_id_hash(tile_id.x + tile_id.y);
#elif OVERLAY_MODE == 3
    lowp vec3 overlay_color = color_from_id_hash(tile_id.z);
#else
    lowp vec3 overlay_color = vertex_color;
#endif
    albedo = mix(albedo, overlay_color, conf.overlay_strength);
#endif

#if CURTAIN_MODE == 2
    if (is_curtain > 0.0) albedo = vec3(1.0, 0.0, 0.0);
#endif
    if (conf.wireframe_mode == 2u) albedo = vec3(1.0);
    texout_albedo = albedo;
}
