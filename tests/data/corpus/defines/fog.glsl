// Only included with -D USE_FOG.
vec3 apply_fog(vec3 c, float t) {
    return mix(c, FOG_COLOR, t);  // ERROR: undeclared 'FOG_COLOR'
}
