// overlay_steepness.glsl: the steepness overlay (compose overlay 101, REFERENCE section 5).
//
// steep = 1 - n.z; bin = int(steep * 8 + 0.5) into 9 colours; the alpha fades linearly to 0
// at 20 km and is 0 for sky pixels (dist < 0).
// Not in the original: the bin is clamped to 0..8. The original indexed out of bounds for
// normals with n.z <= -0.0625 (steep >= 1.0625), which terrain never produces.
//
// Defines read: none.
// Includes: none.
#pragma once

const lowp vec3 STEEPNESS_COLORS[9] = vec3[9](
    vec3(254.0, 249.0, 249.0) / 255.0,
    vec3(51.0, 249.0, 49.0) / 255.0,
    vec3(242.0, 228.0, 44.0) / 255.0,
    vec3(255.0, 169.0, 45.0) / 255.0,
    vec3(255.0, 48.0, 45.0) / 255.0,
    vec3(255.0, 79.0, 249.0) / 255.0,
    vec3(183.0, 69.0, 253.0) / 255.0,
    vec3(135.0, 44.0, 253.0) / 255.0,
    vec3(49.0, 49.0, 253.0) / 255.0);

// rgb = bin colour, a = distance fade (multiply by overlay_strength before mixing)
lowp vec4 overlay_steepness(highp vec3 normal, highp float dist) {
    highp float steepness = 1.0 - normal.z;
    highp float alpha = dist < 0.0 ? 0.0 : 1.0 - min(dist / 20000.0, 1.0);
    int bin = clamp(int(steepness * 8.0 + 0.5), 0, 8);
    return vec4(STEEPNESS_COLORS[bin], alpha);
}
