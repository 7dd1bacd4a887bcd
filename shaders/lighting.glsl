// lighting.glsl: the original's Blinn-Phong (REFERENCE section 4), camera-relative.
//
// m = material_light_response (ambient, diffuse, specular factors, shininess):
//   ambient  = m.r * albedo * amb.rgb * amb.a * ao
//   L = -normalize(sun_light_dir), V = normalize(eye - p) (eye = 0 camera-relative)
//   diffuse  = m.g * albedo * max(0, n.L)
//   specular = m.b * pow(max(0, n.normalize(L + V)), m.a)
//   colour   = ambient + sun.rgb * sun.a * (diffuse + specular) * (1 - shadow)
//
// Defines read: none.
// Includes: ubo/shared_config.glsl
#pragma once

#include "ubo/shared_config.glsl"

highp vec3 blinn_phong(highp vec3 albedo, highp vec3 pos_cws, highp vec3 normal, highp float ao,
                       highp float shadow_term) {
    highp vec4 m = conf.material_light_response;
    highp vec3 ambient = m.r * albedo * conf.amb_light.rgb * conf.amb_light.a * ao;
    highp vec3 to_light = -normalize(conf.sun_light_dir.xyz);
    highp vec3 to_eye = normalize(-pos_cws);
    highp vec3 diffuse = m.g * albedo * max(0.0, dot(normal, to_light));
    highp vec3 specular = vec3(m.b * pow(max(0.0, dot(normal, normalize(to_light + to_eye))), m.a));
    return ambient + conf.sun_light.rgb * conf.sun_light.a * (diffuse + specular) * (1.0 - shadow_term);
}
