// atmosphere_bg.frag: the sky background into a 1 x H buffer (REFERENCE sections 3, 4).
//
// The sky depends only on the vertical angle, so one column is enough: with a 1-pixel-wide
// target texcoords.x is 0.5, the view ray of the screen's centre column at this row. The ray
// starts at the camera (km) and runs 2000 km, or to the ground plane z = ground_height when it
// points down; Simpson's rule with ATMOSPHERE_SKY_STEPS steps. Compose samples the buffer at its
// own texcoords (x is irrelevant): it shows wherever no terrain is drawn, so below the horizon
// it is what lies beyond the data (past a DEM's edge, over nodata).
// The original carried black behind every ray, so beyond the end of the data a dark band of
// "sky" showed below the horizon. Here a ray that reaches the ground ends on a lit ground of a
// neutral albedo (GROUND_ALBEDO), shaded as the terrain is (lighting.glsl's Blinn-Phong with
// the sun of shared_config, normal +z, no occlusion or shadow; unlit albedo when phong is off)
// and seen through the same atmosphere: in-scattering + transmittance * ground. Rays that end
// in the air (above the horizon, or grazing past 2000 km) still carry black.
// The plane sits at ground_height (world z: alt / cos(lat)): the renderer sets the median height
// of the data's cut (passes_geometry.ground_height), so the ground meets the terrain's last
// pixels at the distance they are seen at and the haze on both sides of the cut matches; at sea
// level it lay cam_z / (cam_z - cut_z) times farther (1.8x from 3.5 km over the Dolomites'
// 1.5 km cut), a hazier band above the cut. A plane is still exact per row of the 1 x H
// column. Unset (the browser viewer sets none): 0, sea level.
//
// Defines read: ATMOSPHERE_SKY_STEPS (int, default 1000, even) via atmosphere.glsl.
// Includes: precision.glsl, ubo/camera_config.glsl, ubo/shared_config.glsl, atmosphere.glsl,
//           lighting.glsl
// Drawn with screen_pass.vert.

#include "precision.glsl"
#include "ubo/camera_config.glsl"
#include "ubo/shared_config.glsl"
#include "atmosphere.glsl"
#include "lighting.glsl"

// a neutral grey-green: the hypsometric tint's 300 m lowland (0.44, 0.58, 0.32) about half
// desaturated, so the ground beyond the data does not pass for measured terrain, and near the
// terrain's brightness, so no band shows (tests/renderer/test_data_edge.py measures both sides)
const highp vec3 GROUND_ALBEDO = vec3(0.46, 0.52, 0.38);

uniform highp float ground_height;  // world z of the plane beyond the data; below the camera

in highp vec2 texcoords;
layout(location = 0) out lowp vec4 out_color;

void main() {
    highp vec4 unprojected = camera.inv_proj * vec4(texcoords * 2.0 - 1.0, 1.0, 1.0);
    highp vec3 ray_dir = normalize((camera.inv_view * vec4(unprojected.xyz / unprojected.w, 0.0)).xyz);
    highp vec3 origin_km = camera.position.xyz / 1000.0;
    highp float ray_length = 2000.0;
    highp vec3 behind = vec3(0.0);
    highp float above_ground_km = origin_km.z - ground_height / 1000.0;
    if (ray_dir.z < 0.0 && -above_ground_km / ray_dir.z < ray_length) {
        ray_length = -above_ground_km / ray_dir.z;
        behind = GROUND_ALBEDO;
        if (conf.phong_enabled != 0u)
            behind = blinn_phong(GROUND_ALBEDO, ray_dir * (ray_length * 1000.0), vec3(0.0, 0.0, 1.0), 1.0, 0.0);
    }
    highp vec3 sky = calculate_atmospheric_light(origin_km, ray_dir, ray_length, behind, ATMOSPHERE_SKY_STEPS);
    out_color = vec4(sky, 1.0);
}
