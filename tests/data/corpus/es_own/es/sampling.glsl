#pragma once
uniform sampler2D albedo;
vec4 sample_albedo(vec2 uv) {
    gl_FragColor = texture(albedo, uv);  // ERROR: undeclared 'gl_FragColor', not in GLSL ES 3.00
    return texture(albedo, uv);
}
