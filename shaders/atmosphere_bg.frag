// atmosphere_bg.frag: the sky background into a 1 x H buffer (REFERENCE sections 3, 4).
//
// The sky depends only on the vertical angle, so one column is enough: with a 1-pixel-wide
// target texcoords.x is 0.5, the view ray of the screen's centre column at this row. The ray
// starts at the camera (km), runs 2000 km or to z = 0 when it points down, and carries black
// behind it; Simpson's rule with ATMOSPHERE_SKY_STEPS steps. Compose samples the buffer at its
// own texcoords (x is irrelevant).
//
// Defines read: ATMOSPHERE_SKY_STEPS (int, default 1000, even) via atmosphere.glsl.
// Includes: precision.glsl, ubo/camera_config.glsl, atmosphere.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "atmosphere.glsl"

in highp vec2 texcoords;
layout(location = 0) out lowp vec4 out_color;

void main() {
    highp vec4 unprojected = camera.inv_proj * vec4(texcoords * 2.0 - 1.0, 1.0, 1.0);
    highp vec3 ray_dir = normalize((camera.inv_view * vec4(unprojected.xyz / unprojected.w, 0.0)).xyz);
    highp vec3 origin_km = camera.position.xyz / 1000.0;
    highp float ray_length = 2000.0;
    if (ray_dir.z < 0.0) ray_length = min(ray_length, -origin_km.z / ray_dir.z);
    highp vec3 sky = calculate_atmospheric_light(origin_km, ray_dir, ray_length, vec3(0.0), ATMOSPHERE_SKY_STEPS);
    out_color = vec4(sky, 1.0);
}
