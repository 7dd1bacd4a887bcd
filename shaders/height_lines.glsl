// height_lines.glsl: the original's contour lines in compose (REFERENCE section 7).
//
// Every 100 world-z units (world z is Mercator-scaled: 100 units = 68 m at 47 N, as coded);
// width (2 + d / 5000) * 5 * max(0.01, (1 - n.z) / 2); the line alpha fades from 1 at the
// camera to 0 at 20 km and lines stop below alpha 0.05; a line pixel is darkened by 0.2.
// The test is the original's: rest = alt - trunc(alt / 100) * 100 - width / 2 < width.
//
// Defines read: none.
// Includes: ubo/camera_config.glsl
#pragma once

#include "ubo/camera_config.glsl"

highp vec3 apply_height_lines(highp vec3 colour, highp vec3 pos_cws, highp vec3 normal, highp float dist) {
    if (dist <= 0.0) return colour;
    highp float alpha_line = 1.0 - min(dist / 20000.0, 1.0);
    if (alpha_line <= 0.05) return colour;
    highp float line_width = (2.0 + dist / 5000.0) * 5.0 * max(0.01, (1.0 - normal.z) / 2.0);
    highp float alt = pos_cws.z + camera.position.z;
    highp float alt_rest = (alt - float(int(alt / 100.0)) * 100.0) - line_width / 2.0;
    if (alt_rest < line_width) colour = mix(colour, colour - 0.2, alpha_line);
    return colour;
}
