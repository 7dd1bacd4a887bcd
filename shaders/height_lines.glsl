// height_lines.glsl: contour lines in compose; HEIGHT_LINES picks the method.
//
// 1 the original (REFERENCE section 7), kept as coded: every 100 world-z units (world z is
//   Mercator-scaled: 100 units = 68 m at 47 N); width (2 + d / 5000) * 5 * max(0.01, (1 - n.z) / 2)
//   in height units, so its screen width grows with slope and distance; alpha fades from 1 at the
//   camera to 0 at 20 km, lines stop below alpha 0.05; a line pixel is darkened by 0.2.
//   The test is the original's: rest = alt - trunc(alt / 100) * 100 - width / 2 < width.
// 2 true metres: h = world z * cos(lat) (lat from world y), a line every height_lines_interval m
//   (default 100) and a major line (twice as wide) every height_lines_major_every-th (default 5).
//   Width is height_lines_width_px pixels (default 1.5) everywhere: the distance to the nearest
//   contour is measured in pixels as |h - contour| / |grad h| (screen-space gradient, not
//   fwidth: its L1 norm would thin diagonal lines by up to sqrt 2) and box-filtered.
//   Flat-ground guard: where |grad h| is below HEIGHT_LINES_FLAT_SLOPE times the pixel's ground
//   footprint (or float noise), there is no line: a lake exactly at a contour height would
//   otherwise fill in with noise. Lines fade where they come closer than ~3-6 px (distance,
//   silhouettes, where the gradient is meaningless), minor lines before major ones.  The spacing
//   for the fade takes the larger of two gradients: the screen-space one of the point-sampled
//   heights, and the surface's own (|n.xy| = sin(slope) per unit of surface length, from the
//   G-buffer normal) times the pixel's longer 3D footprint (dFdx/dFdy of the position).  On a
//   plane seen along its normal both are the same number; seen at a grazing angle, where a pixel
//   row steps kilometres over the ground, the second is the larger (the worst direction of a
//   contour), so the dense distant lines fade before they break up into horizontal stripes.
//   Grazing fade: where the pixel's 3D footprint is more than 6 times (gone at 12: a view
//   below ~5 deg to the surface) longer one way than the other, a contour's course along the
//   long way is sampled that much more coarsely and breaks into dashes however far apart the
//   lines are (distant plains), so the lines fade there too.
//
// Uniforms (2 only; 0 or less means the default): height_lines_interval, height_lines_major_every,
//           height_lines_width_px.
// Defines read: HEIGHT_LINES (1 or 2; default 1), HEIGHT_LINES_FLAT_SLOPE (float, default 1.0e-3).
// Includes: ubo/camera_config.glsl
#pragma once

#include "ubo/camera_config.glsl"

#ifndef HEIGHT_LINES
#define HEIGHT_LINES 1  // includers without the axis (benchmarks/uber) keep the original's
#endif

#if HEIGHT_LINES == 1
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
#else
#ifndef HEIGHT_LINES_FLAT_SLOPE
#define HEIGHT_LINES_FLAT_SLOPE 1.0e-3
#endif

uniform highp float height_lines_interval;
uniform highp float height_lines_major_every;
uniform highp float height_lines_width_px;

// coverage of a contour family with this spacing (metres), line width in pixels
// (fade_grad >= grad: the gradient that decides the fade, see above)
highp float height_line_coverage(highp float h, highp float grad, highp float fade_grad, highp float spacing,
                                 highp float width) {
    highp float px_to_line = abs(h - spacing * floor(h / spacing + 0.5)) / grad;
    highp float coverage = clamp(width * 0.5 + 0.5 - px_to_line, 0.0, 1.0);
    return coverage * smoothstep(3.0, 6.0, spacing / fade_grad);
}

highp vec3 apply_height_lines(highp vec3 colour, highp vec3 pos_cws, highp vec3 normal, highp float dist) {
    // derivatives first: they need every pixel of the quad (no branch before them)
    highp vec3 pos_ws = pos_cws + camera.position.xyz;
    highp float scale = 1.0 / cosh(pos_ws.y / 6378137.0);  // world units -> true metres: cos(lat) = 1 / cosh(y / R)
    highp float h = pos_ws.z * scale;
    highp float grad = length(vec2(dFdx(h), dFdy(h)));
    highp vec3 step_x = dFdx(pos_cws), step_y = dFdy(pos_cws);
    highp float footprint = max(length(step_x.xy), length(step_y.xy)) * scale;
    // metres of height per pixel in the footprint's worst direction (see above)
    highp float long_step = max(length(step_x), length(step_y));
    highp float fade_grad = max(grad, length(normal.xy) * long_step * scale);
    highp float grazing = 1.0 - smoothstep(6.0, 12.0, long_step / max(min(length(step_x), length(step_y)), 1e-6));
    if (dist <= 0.0) return colour;
    if (grad <= max(HEIGHT_LINES_FLAT_SLOPE * footprint, 2.0e-6 * (abs(h) + 1.0))) return colour;
    highp float interval = height_lines_interval > 0.0 ? height_lines_interval : 100.0;
    highp float major_every = height_lines_major_every > 0.0 ? floor(height_lines_major_every + 0.5) : 5.0;
    highp float width = height_lines_width_px > 0.0 ? height_lines_width_px : 1.5;
    highp float coverage = max(height_line_coverage(h, grad, fade_grad, interval, width),
                               height_line_coverage(h, grad, fade_grad, interval * major_every, 2.0 * width));
    return colour - 0.2 * coverage * grazing;
}
#endif
