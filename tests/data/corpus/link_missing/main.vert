// ES: a fragment input without a vertex output is a link error (Mesa only; glslang does not check).
out vec2 v_uv;
void main() { gl_Position = vec4(0.0); v_uv = vec2(0.0); }
