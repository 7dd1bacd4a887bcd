// tile_geometry.glsl: one terrain tile's mesh from gl_VertexID (REFERENCE section 1), shared by
// the geometry pass (tile.vert) and the shadow cascades (shadowmap.vert).
//
// Vertex ids 0 .. N*N-1: the N x N grid, row-major, row 0 = north, col 0 = west (N = 65:
// 64 cells plus the shared border). Ids N*N .. N*N + 4(N-1) - 1: the curtain (skirt) ring,
// anticlockwise from the south-east corner: east edge south -> north, north edge east -> west,
// west edge north -> south, south edge west -> east; each curtain vertex sits below its
// border vertex by curtain_settings.z (150 m reference height; with curtain_settings.y == 1
// scaled by clamp(dist / 100 km, 0.2, 1)). CURTAIN_MODE 0 leaves the curtain at the border,
// so its triangles have no area (the original drew and discarded them: same image).
// Heights: R16UI texel = raw (R * 256 + G of the PNG), alt = raw / 8 m, world z = alt / cos(lat)
// with lat from the vertex's world y; positions are camera-relative (the CPU subtracts the
// camera in double precision and passes the tile bounds relative to the camera).
// Normals (NORMAL_MODE 1, done by tile.vert): central differences of the four neighbours,
// n = normalize(hL - hR, hD - hU, 2 * cell).  Height texture N x N (the original): the samples
// clamp at the tile border, so the difference is one-sided over one cell there (half the slope:
// light lines along the borders).  (N + 2) x (N + 2) (the renderer's default, TileTextures): the
// tile's N x N inside a one-texel apron holding the neighbouring tiles' next row/column
// (terrain/apron.py), so the border normals see both tiles; the positions read the inner N x N
// only (unchanged), the normals reach one texel into the apron.  Told apart by textureSize.
// No data: the G channel is 1 where the tile's own sample rests on no data (heights extrapolated
// over nodata or clamped beyond the DEM's edge: TileData.valid False), 0 where it is valid; an
// R16UI texture (every tile with all samples valid, the browser viewer's tiles) reads G = 0, the
// GL / ES rule for missing components, so it needs no second channel. TileVertex.nodata carries
// the flag, and the surface is cut where its linear interpolation crosses 0.5 (a straight cut
// half a cell beyond the last valid row, column or sample; curtains follow their border vertex):
// desktop GL (gl330): tile_vertex writes gl_ClipDistance[0] = 0.5 - nodata, so the rasteriser
// never sees the part over no data (the renderer enables GL_CLIP_DISTANCE0 around tile draws:
// passes_geometry.TileDrawer; no fragment discard, which costs the depth test's early write);
// GLSL ES 3.00 has no gl_ClipDistance: the stages pass nodata on (tile.vert, shadowmap.vert)
// and the fragment stages discard above 0.5 instead (the same cut).
//
// Uniforms: tile_bounds (xmin, ymin, xmax, ymax relative to the camera, metres),
//           height_texture (usampler2D, R16UI or RG16UI with the no-data flag in G, N x N or
//                           (N + 2) x (N + 2) with the apron, NEAREST).
// Defines read:
//   CURTAIN_MODE        int  default 1   0 off, 1 normal, 2 highlight, 3 hide non-curtain
//                                        (only 0 vs. 1..3 matters here)
//   TILE_EDGE_VERTICES  int  default 65  vertices per tile edge (not a variant axis)
// Includes: ubo/camera_config.glsl, ubo/shared_config.glsl
#pragma once

#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"

#ifndef CURTAIN_MODE
#define CURTAIN_MODE 1
#endif
#if CURTAIN_MODE < 0 || CURTAIN_MODE > 3
#error CURTAIN_MODE must be 0 (off), 1 (normal), 2 (highlight) or 3 (hide non-curtain)
#endif
#ifndef TILE_EDGE_VERTICES
#define TILE_EDGE_VERTICES 65
#endif
#if TILE_EDGE_VERTICES < 2
#error TILE_EDGE_VERTICES must be at least 2
#endif

uniform highp vec4 tile_bounds;
uniform highp usampler2D height_texture;

const highp float TILE_PI = 3.14159265358979323846;
const highp float TILE_ORIGIN_SHIFT = 20037508.342789244;  // pi * 6378137

struct TileVertex {
    highp vec3 position;       // camera-relative world position
    highp ivec2 texel;         // (col, row) in the height texture
    highp vec2 uv;             // (col, row) / (N - 1), for the ortho texture
    highp float height_scale;  // world z per raw height unit: 0.125 / cos(lat)
    highp float is_curtain;    // 1.0 for curtain vertices, else 0.0
    highp float nodata;        // 1.0 where the height sample rests on no data, else 0.0
};

// 1 / cos(lat) at Web Mercator y: lat = gd(y pi / S) and sec(gd(x)) = cosh(x), so exp's few ulps
// replace atan, exp and cos (llvmpipe: 3e-6 relative at 45 deg, 2e-5 at 85 deg; cosh 2-5e-7)
highp float tile_sec_lat(highp float y) {
    return cosh(y * TILE_PI / TILE_ORIGIN_SHIFT);
}

// 1 with the neighbours' apron ((N + 2) x (N + 2) texture), 0 without (N x N)
highp int tile_height_apron() {
    return clamp((textureSize(height_texture, 0).x - TILE_EDGE_VERTICES) / 2, 0, 1);
}

// the tile's own texel at (col, row) of the N x N grid, clamped to it: r raw height, g no-data flag
highp uvec4 tile_height_texel(highp ivec2 texel) {
    return texelFetch(height_texture, clamp(texel, ivec2(0), ivec2(TILE_EDGE_VERTICES - 1))
                                      + ivec2(tile_height_apron()), 0);
}

// the tile's own sample at (col, row) of the N x N grid, clamped to it (positions)
highp uint tile_height_raw(highp ivec2 texel) {
    return tile_height_texel(texel).r;
}

// a sample for the normals: may reach one texel beyond the grid, into the apron (the
// neighbour's heights); clamped to the texture (without an apron: to the tile, as the original)
highp uint tile_height_raw_normal(highp ivec2 texel) {
    highp int apron = tile_height_apron();
    return texelFetch(height_texture, clamp(texel + ivec2(apron), ivec2(0),
                                            ivec2(TILE_EDGE_VERTICES - 1 + 2 * apron)), 0).r;
}

// (col, row) of a grid or curtain vertex id
highp ivec2 tile_vertex_cell(highp int vertex_id, out bool is_curtain) {
    const int n = TILE_EDGE_VERTICES;
    highp int row = vertex_id / n;
    highp int col = vertex_id - row * n;
    highp int c = vertex_id - n * n;
    is_curtain = c >= 0;
    if (c >= 0) {
        if (c < n) {
            row = n - 1 - c;
            col = n - 1;
        } else if (c < 2 * n - 1) {
            row = 0;
            col = n - 2 - (c - n);
        } else if (c < 3 * n - 2) {
            row = c - 2 * n + 2;
            col = 0;
        } else {
            row = n - 1;
            col = c - 3 * n + 3;
        }
    }
    return ivec2(col, row);
}

TileVertex tile_vertex(highp int vertex_id) {
    const highp float n_quads = float(TILE_EDGE_VERTICES - 1);
    bool curtain;
    TileVertex v;
    v.texel = tile_vertex_cell(vertex_id, curtain);
    v.is_curtain = curtain ? 1.0 : 0.0;
    v.uv = vec2(v.texel) / n_quads;
    highp vec2 quad_size = (tile_bounds.zw - tile_bounds.xy) / n_quads;
    v.position.x = float(v.texel.x) * quad_size.x + tile_bounds.x;
    v.position.y = float(TILE_EDGE_VERTICES - 1 - v.texel.y) * quad_size.y + tile_bounds.y;
    v.height_scale = 0.125 * tile_sec_lat(v.position.y + camera.position.y);
    highp uvec4 texel = tile_height_texel(v.texel);
    v.position.z = float(texel.r) * v.height_scale - camera.position.z;
    v.nodata = texel.g != 0u ? 1.0 : 0.0;
#ifndef GL_ES
    gl_ClipDistance[0] = 0.5 - v.nodata;  // the no-data cut (see above); ES: discard in the fragment stage
#endif
#if CURTAIN_MODE != 0
    if (curtain) {
        highp float curtain_height = conf.curtain_settings.z;
        if (conf.curtain_settings.y == 1.0)
            curtain_height *= clamp(length(v.position) / 100000.0, 0.2, 1.0);
        v.position.z -= curtain_height;
    }
#endif
    return v;
}

// central differences; cell = tile width / (N - 1); at the border through the apron
highp vec3 tile_vertex_normal(TileVertex v) {
    highp float h_left = float(tile_height_raw_normal(v.texel - ivec2(1, 0))) * v.height_scale;
    highp float h_right = float(tile_height_raw_normal(v.texel + ivec2(1, 0))) * v.height_scale;
    highp float h_down = float(tile_height_raw_normal(v.texel + ivec2(0, 1))) * v.height_scale;
    highp float h_up = float(tile_height_raw_normal(v.texel - ivec2(0, 1))) * v.height_scale;
    highp vec2 quad_size = (tile_bounds.zw - tile_bounds.xy) / float(TILE_EDGE_VERTICES - 1);
    return normalize(vec3(h_left - h_right, h_down - h_up, quad_size.x + quad_size.y));
}
