// encoder.glsl: G-buffer encodings (REFERENCE section 5).
//
// octahedral_encode / octahedral_decode: unit normal <-> RG16UI (2 x 16 bit).
//   OCTAHEDRAL_ENCODER 0, the original: the lower hemisphere is folded with ONE sign for both
//     components (+1 only when x >= 0 and y >= 0), the decoder unfolds the same way, and the
//     encoder truncates. Upward normals are fine (max error 0.0073 deg); about half of the
//     downward normals decode into the wrong quadrant (errors up to 180 deg).
//   OCTAHEDRAL_ENCODER 1, correct: per-component sign when folding and unfolding, rounding
//     to the nearest code (max error 0.0037 deg over the sphere); a zero vector encodes +z.
//   The decoder always matches the encoder of the same variant: every stage that writes or
//   reads the normal buffer must be built with the same value.
// distance_encode_log32 / distance_decode_log32: R32UI read-back distance,
//   u = uint(log(d) / 13 * 4294967295); d < 1 (and NaN) -> 0u, d >= e^13 -> 0xFFFFFFFFu
//   (outside 1 <= d < e^13 the float -> uint conversion would be undefined).
//
// Defines read:
//   OCTAHEDRAL_ENCODER  int  default 0  allowed 0 (original), 1 (correct)
// Includes: none.
#pragma once

#ifndef OCTAHEDRAL_ENCODER
#define OCTAHEDRAL_ENCODER 0
#endif
#if OCTAHEDRAL_ENCODER != 0 && OCTAHEDRAL_ENCODER != 1
#error OCTAHEDRAL_ENCODER must be 0 (original) or 1 (correct)
#endif

#if OCTAHEDRAL_ENCODER == 0

highp vec2 octahedral_wrap(highp vec2 v) {
    return (1.0 - abs(v.yx)) * ((v.x >= 0.0 && v.y >= 0.0) ? 1.0 : -1.0);
}

highp uvec2 octahedral_encode(highp vec3 normal) {
    normal /= abs(normal.x) + abs(normal.y) + abs(normal.z);
    if (normal.z < 0.0) normal.xy = octahedral_wrap(normal.xy);
    normal.xy = normal.xy * 0.5 + 0.5;
    return uvec2(normal.xy * 65535.0);
}

highp vec3 octahedral_decode(highp uvec2 code) {
    highp vec2 f = vec2(code) / 65535.0 * 2.0 - 1.0;
    highp vec3 n = vec3(f.x, f.y, 1.0 - abs(f.x) - abs(f.y));
    highp float t = clamp(-n.z, 0.0, 1.0);
    n.xy += (n.x >= 0.0 && n.y >= 0.0) ? -t : t;
    return normalize(n);
}

#else

highp vec2 octahedral_sign(highp vec2 v) {
    return vec2(v.x >= 0.0 ? 1.0 : -1.0, v.y >= 0.0 ? 1.0 : -1.0);
}

highp uvec2 octahedral_encode(highp vec3 normal) {
    highp float l1 = abs(normal.x) + abs(normal.y) + abs(normal.z);
    if (!(l1 > 0.0)) return uvec2(32768u, 32768u);
    highp vec3 n = normal / l1;
    highp vec2 e = n.xy;
    if (n.z < 0.0) e = (1.0 - abs(n.yx)) * octahedral_sign(n.xy);
    return uvec2(floor(clamp(e * 0.5 + 0.5, 0.0, 1.0) * 65535.0 + 0.5));
}

highp vec3 octahedral_decode(highp uvec2 code) {
    highp vec2 f = vec2(code) / 65535.0 * 2.0 - 1.0;
    highp vec3 n = vec3(f.x, f.y, 1.0 - abs(f.x) - abs(f.y));
    highp float t = clamp(-n.z, 0.0, 1.0);
    n.xy -= octahedral_sign(n.xy) * t;
    return normalize(n);
}

#endif

highp uint distance_encode_log32(highp float dist) {
    if (!(dist >= 1.0)) return 0u;
    highp float x = log(dist) / 13.0;
    if (x >= 1.0) return 0xFFFFFFFFu;
    return uint(x * 4294967295.0);
}

highp float distance_decode_log32(highp uint code) {
    return exp(float(code) / 4294967295.0 * 13.0);
}
