// hashing.glsl: the original's integer hash (REFERENCE section 5) and the id colour made from it.
//
// Used by the id overlays: tile (2), zoom (3), vertex id (4), shadow cascade (103).
// Arithmetic is uint32 and wraps, as in the original; the constants are exact.
//
// Defines read: none.
// Includes: none.
#pragma once

highp uint id_hash(highp uint a) {
    highp uint b = (a + 2127912214u) + (a << 12u);
    b = (b ^ 3345072700u) ^ (b >> 19u);
    b = (b + 374761393u) + (b << 5u);
    b = (b + 3551683692u) ^ (b << 9u);
    b = (b + 4251993797u) + (b << 3u);
    b = (b ^ 3042660105u) ^ (b >> 16u);
    return b;
}

// (b & 255, (b >> 8) & 255, (b >> 16) & 255) / 255
lowp vec3 color_from_id_hash(highp uint a) {
    highp uint b = id_hash(a);
    return vec3(float(b & 255u), float((b >> 8u) & 255u), float((b >> 16u) & 255u)) / 255.0;
}
