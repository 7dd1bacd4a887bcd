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
// FORWARD_SHADING 1 (the forward pipeline, with OVERLAY_MODE 0-5 only): no G-buffer; location 0
// is the shaded colour: the albedo above lit and fogged by terrain_shading.glsl (compose's code,
// with the normal normalised as the octahedral code does, ao 1, no shadow), mixed with the sky
// buffer's row by the 300-600 km fade, as compose does. The frame draws the sky first (compose's
// FORWARD_SHADING variant), then the tiles front to back with the depth test on.
// No data: terrain whose heights were extrapolated over nodata or clamped beyond the DEM's edge is
// not drawn, in every mode (the G-buffer keeps the sky there; the sky buffer shows the ground):
// desktop GL clips it in the vertex stage (tile_geometry.glsl); GLSL ES discards here where the
// interpolated var_nodata exceeds 0.5 (the same cut).
// Curtains (CURTAIN_MODE): 2 paints curtain fragments red (no overlay), 3 discards every
// non-curtain fragment. The original returned early in mode 2 and for wireframe_mode 2
// (white) without writing the other targets; here they are always written.
//
// Uniforms: ortho_texture (sampler2D, 256 x 256 RGB, v = 0 is the north edge),
//           tile_id (uvec3: x, y (TMS), zoom), texin_atmosphere (1 x H sky, FORWARD_SHADING 1),
//           plus the UBOs.
// Defines read:
//   NORMAL_MODE         int  default 1  0 per fragment normalize(cross(dFdx(p), dFdy(p))), 1 per vertex
//   CURTAIN_MODE        int  default 1  0 off, 1 normal, 2 highlight, 3 hide non-curtain
//   OVERLAY_MODE        int  default 0  tested for 1-5 (see overlay_modes.glsl)
//   OCTAHEDRAL_ENCODER  int  default 0  0 original, 1 correct (see encoder.glsl)
//   DISTANCE_ENCODING   int  default 0  read-back code in location 3: 0 the original's log32
//                                       (1 .. e^13 units only), 1 the float32 bits (no limit)
//   FORWARD_SHADING     int  default 0  1 forward shading (read only with OVERLAY_MODE < 100)
// Includes: precision.glsl, overlay_modes.glsl, ubo/shared_config.glsl, encoder.glsl,
//           hashing.glsl (OVERLAY_MODE 2, 3 only), terrain_shading.glsl (FORWARD_SHADING 1)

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
#ifndef FORWARD_SHADING
#define FORWARD_SHADING 0
#endif
#if FORWARD_SHADING != 0 && FORWARD_SHADING != 1
#error FORWARD_SHADING must be 0 (deferred) or 1 (forward)
#endif
// the axis's constraint on this program's axes: compose overlays keep the G-buffer
#if FORWARD_SHADING == 1 && OVERLAY_MODE < 100
#define TILE_FORWARD 1
#include "terrain_shading.glsl"
uniform lowp sampler2D texin_atmosphere;
#else
#define TILE_FORWARD 0
#endif

uniform lowp sampler2D ortho_texture;

in highp vec3 var_pos_cws;
in highp vec2 var_uv;
#ifdef GL_ES
in highp float var_nodata;
#endif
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

#if TILE_FORWARD == 1
layout(location = 0) out lowp vec4 out_color;
#else
layout(location = 0) out lowp vec3 texout_albedo;
layout(location = 1) out highp vec4 texout_position;
layout(location = 2) out highp uvec2 texout_normal;
layout(location = 3) out highp uint texout_depth;
#endif

void main() {
#ifdef GL_ES
    if (var_nodata > 0.5) discard;  // no data (ES has no gl_ClipDistance: tile_geometry.glsl)
#endif
#if CURTAIN_MODE == 3
    if (is_curtain == 0.0) discard;
#endif
    highp float dist = length(var_pos_cws);
#if TILE_FORWARD == 0
    texout_position = vec4(var_pos_cws, dist);
#if DISTANCE_ENCODING == 1
    texout_depth = floatBitsToUint(dist);  // exact float32 distance; 0u (the clear value) is sky
#else
    texout_depth = distance_encode_log32(dist);
#endif
#endif

#if NORMAL_MODE == 1
    highp vec3 normal = var_normal;  // not renormalised, as in the original
#else
    highp vec3 normal = normalize(cross(dFdx(var_pos_cws), dFdy(var_pos_cws)));
#endif
#if TILE_FORWARD == 0
    texout_normal = octahedral_encode(normal);
#endif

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
#if TILE_FORWARD == 1
    highp vec3 shaded = shade_terrain(albedo, var_pos_cws, normalize(normal), dist, 1.0, 0.0);
    highp vec2 sky_uv = vec2(0.5, gl_FragCoord.y / float(textureSize(texin_atmosphere, 0).y));
    out_color = vec4(mix(texture(texin_atmosphere, sky_uv).rgb, shaded, atmosphere_terrain_fade(dist)), 1.0);
#else
    texout_albedo = albedo;
#endif
}
