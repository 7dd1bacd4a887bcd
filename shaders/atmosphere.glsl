// atmosphere.glsl: the original's single-scattering atmosphere (REFERENCE section 4).
//
// Units are km; heights are world z (Mercator-scaled, as in the original). Flat earth,
// atmosphere 100 km high, density exp(-0.13 h), Rayleigh-like beta = (400 / lambda)^4 * 0.04
// for lambda = (700, 560, 440) nm, phase 0.75 (1 + cos^2) with cos = ray_dir.z (the original
// puts the "sun" of the phase function at the zenith), optical depths integrated in closed
// form, in-scattering by Simpson's 1/3 rule over an even number of steps.
//   calculate_atmospheric_light(origin_km, ray_dir, length_km, colour, steps)
//     = in-scattered light + transmittance * colour
//   atmosphere_terrain_fade(dist_m): 1 below 300 km, 0 beyond 600 km (terrain into sky)
// ATMOSPHERE_START_SAMPLE_FIX 0 reproduces the original, whose first Simpson sample (at the
// ray origin) takes the view-ray optical depth of the whole ray length instead of 0; 1 fixes
// it (a named improvement, off by default).
//
// Defines read:
//   ATMOSPHERE_SKY_STEPS         int  default 1000  even, >= 2  (steps for the sky buffer)
//   ATMOSPHERE_TERRAIN_STEPS     int  default 10    even, >= 2  (steps along terrain view rays)
//   ATMOSPHERE_START_SAMPLE_FIX  int  default 0     0 (original), 1 (fixed first sample)
// Includes: none.
#pragma once

#ifndef ATMOSPHERE_SKY_STEPS
#define ATMOSPHERE_SKY_STEPS 1000
#endif
#ifndef ATMOSPHERE_TERRAIN_STEPS
#define ATMOSPHERE_TERRAIN_STEPS 10
#endif
#ifndef ATMOSPHERE_START_SAMPLE_FIX
#define ATMOSPHERE_START_SAMPLE_FIX 0
#endif
#if ATMOSPHERE_SKY_STEPS < 2 || ATMOSPHERE_SKY_STEPS % 2 != 0
#error ATMOSPHERE_SKY_STEPS must be even and >= 2 (Simpson's rule)
#endif
#if ATMOSPHERE_TERRAIN_STEPS < 2 || ATMOSPHERE_TERRAIN_STEPS % 2 != 0
#error ATMOSPHERE_TERRAIN_STEPS must be even and >= 2 (Simpson's rule)
#endif

const highp float ATMOSPHERE_HEIGHT_KM = 100.0;
const highp float ATMOSPHERE_DENSITY_FALLOFF = 0.13;
const highp vec3 ATMOSPHERE_WAVELENGTHS_NM = vec3(700.0, 560.0, 440.0);

highp vec3 atmosphere_scattering_coefficients() {
    return pow(400.0 / ATMOSPHERE_WAVELENGTHS_NM, vec3(4.0)) * 0.04;
}

highp float atmosphere_density(highp float height_km) {
    return exp(-height_km * ATMOSPHERE_DENSITY_FALLOFF);
}

// integral of the density along a straight ray: start height, dz per km of ray, length
highp float atmosphere_optical_depth(highp float h_start, highp float h_delta, highp float dist) {
    highp float rho_start = atmosphere_density(h_start);
    highp float rho_end = atmosphere_density(h_start + h_delta * dist);
    if (abs(h_delta) < 0.001) return dist * 0.5 * (rho_start + rho_end);
    return (rho_start - rho_end) / (ATMOSPHERE_DENSITY_FALLOFF * h_delta);
}

// light scattered towards the viewer at height h, dist_from_start km along the view ray
highp vec3 atmosphere_in_scattering(highp float h, highp float h_delta, highp float dist_from_start) {
    highp float sun_depth = atmosphere_optical_depth(h, 1.0, ATMOSPHERE_HEIGHT_KM - h);
    highp float view_depth = atmosphere_optical_depth(h, -h_delta, dist_from_start);
    return atmosphere_density(h) * exp(-(sun_depth + view_depth) * atmosphere_scattering_coefficients());
}

highp vec3 atmosphere_integrate(highp float h_start, highp float h_delta, highp float ray_length, int steps) {
    highp float h_end = h_start + h_delta * ray_length;
#if ATMOSPHERE_START_SAMPLE_FIX == 1
    highp vec3 ends = atmosphere_in_scattering(h_start, h_delta, 0.0);
#else
    highp vec3 ends = atmosphere_in_scattering(h_start, h_delta, ray_length);
#endif
    ends += atmosphere_in_scattering(h_end, h_delta, ray_length);
    highp vec3 even = vec3(0.0);
    highp vec3 odd = vec3(0.0);
    for (int i = 1; i < steps; ++i) {
        highp float t = float(i) / float(steps);
        highp vec3 s = atmosphere_in_scattering(mix(h_start, h_end, t), h_delta, t * ray_length);
        if ((i & 1) == 0) even += s; else odd += s;
    }
    return (ray_length / float(steps) / 3.0) * (ends + 2.0 * even + 4.0 * odd);
}

highp vec3 calculate_atmospheric_light(highp vec3 origin_km, highp vec3 ray_dir, highp float length_km,
                                       highp vec3 colour, int steps) {
    highp vec3 beta = atmosphere_scattering_coefficients();
    highp float phase = 0.75 * (1.0 + ray_dir.z * ray_dir.z);
    highp vec3 in_scattered = atmosphere_integrate(origin_km.z, ray_dir.z, length_km, steps) * beta * phase;
    highp vec3 transmittance = exp(-atmosphere_optical_depth(origin_km.z, ray_dir.z, length_km) * beta);
    return in_scattered + transmittance * colour;
}

highp float atmosphere_terrain_fade(highp float dist_m) {
    return clamp(1.0 - (dist_m - 300000.0) / (600000.0 - 300000.0), 0.0, 1.0);
}
