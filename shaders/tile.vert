// tile.vert: geometry pass, vertex stage: one terrain tile per draw (REFERENCE sections 1, 4, 6).
//
// Builds the tile mesh from gl_VertexID (tile_geometry.glsl), projects the camera-relative
// position with camera.view_proj and hands the fragment stage what it needs:
//   var_pos_cws   camera-relative position; var_uv ortho texture coordinates
//   var_normal    NORMAL_MODE 1 only: per-vertex central-difference normal (interpolated)
//   var_nodata    GLSL ES only: 1 where the vertex's height rests on no data, 0 on data
//                 (tile.frag discards above 0.5; desktop GL clips instead: tile_geometry.glsl)
//   is_curtain    CURTAIN_MODE 2, 3 only: 1 on curtain vertices, 0 on the surface
//   vertex_color  OVERLAY_MODE 4, 5 only, flat (provoking vertex): hash of gl_VertexID (4),
//                 the vertex's raw height bytes (R, G, 0) = (raw >> 8, raw & 255, 0) / 255 (5)
//
// Uniforms: see tile_geometry.glsl (tile_bounds, height_texture).
// Defines read:
//   NORMAL_MODE   int  default 1  0 per fragment (dFdx/dFdy), 1 per vertex (central differences)
//   CURTAIN_MODE  int  default 1  0 off, 1 normal, 2 highlight, 3 hide non-curtain
//   OVERLAY_MODE  int  default 0  tested for 4 and 5 only (see overlay_modes.glsl)
// Includes: precision.glsl, overlay_modes.glsl, tile_geometry.glsl (ubo/camera_config.glsl,
//           ubo/shared_config.glsl), hashing.glsl (OVERLAY_MODE 4 only)

#include "precision.glsl"
#include "overlay_modes.glsl"
#include "tile_geometry.glsl"

#ifndef NORMAL_MODE
#define NORMAL_MODE 1
#endif
#if NORMAL_MODE != 0 && NORMAL_MODE != 1
#error NORMAL_MODE must be 0 (per fragment) or 1 (per vertex)
#endif

out highp vec3 var_pos_cws;
out highp vec2 var_uv;
#ifdef GL_ES
out highp float var_nodata;
#endif
#if NORMAL_MODE == 1
out highp vec3 var_normal;
#endif
#if CURTAIN_MODE >= 2
out lowp float is_curtain;
#endif
#if OVERLAY_MODE == 4
#include "hashing.glsl"
flat out lowp vec3 vertex_color;
#elif OVERLAY_MODE == 5
flat out lowp vec3 vertex_color;
#endif

void main() {
    TileVertex v = tile_vertex(gl_VertexID);
    var_pos_cws = v.position;
    var_uv = v.uv;
#ifdef GL_ES
    var_nodata = v.nodata;
#endif
#if NORMAL_MODE == 1
    var_normal = tile_vertex_normal(v);
#endif
#if CURTAIN_MODE >= 2
    is_curtain = v.is_curtain;
#endif
#if OVERLAY_MODE == 4
    vertex_color = color_from_id_hash(uint(gl_VertexID));
#elif OVERLAY_MODE == 5
    highp uint raw = tile_height_raw(v.texel);
    vertex_color = vec3(float(raw >> 8u), float(raw & 255u), 0.0) / 255.0;
#endif
    gl_Position = camera.view_proj * vec4(v.position, 1.0);
}
