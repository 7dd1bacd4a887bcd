// tile_uber.vert: BENCHMARK ONLY (benchmarks/renderer_bench.py). tile.vert as the original wrote
// it: one program for every overlay and normal mode, choosing at run time from shared_config
// (conf.normal_mode, conf.overlay_mode) instead of by #if on injected defines.
//
// Outputs: var_pos_cws, var_uv, var_normal (always declared), vertex_color (flat, always).
// Defines read: CURTAIN_MODE (tile_geometry.glsl; the benchmark keeps it at 1).
// Includes: precision.glsl, tile_geometry.glsl, hashing.glsl (from shaders/, as -I root)

#include "precision.glsl"
#include "tile_geometry.glsl"
#include "hashing.glsl"

out highp vec3 var_pos_cws;
out highp vec2 var_uv;
out highp vec3 var_normal;
flat out lowp vec3 vertex_color;

void main() {
    TileVertex v = tile_vertex(gl_VertexID);
    var_pos_cws = v.position;
    var_uv = v.uv;
    var_normal = vec3(0.0, 0.0, 1.0);
    if (conf.normal_mode == 1u) var_normal = tile_vertex_normal(v);
    vertex_color = vec3(0.0);
    if (conf.overlay_mode == 4u) {
        vertex_color = color_from_id_hash(uint(gl_VertexID));
    } else if (conf.overlay_mode == 5u) {
        highp uint raw = tile_height_raw(v.texel);
        vertex_color = vec3(float(raw >> 8u), float(raw & 255u), 0.0) / 255.0;
    }
    gl_Position = camera.view_proj * vec4(v.position, 1.0);
}
