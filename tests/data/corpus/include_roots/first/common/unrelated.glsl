// Never included: <common/palette.glsl> is not here, so the search goes on to second/.
float unrelated() { return 0.0; }
