// buffers.js: what the Renderer's GL buffers hold (render.js uploads them): the three std140
// uniform blocks (offsets: shaders/ubo/*.glsl, as renderer/scene/ubo_blocks.py packs them) and
// the index strip every tile is drawn with.

import { columnMajor } from "./camera.js";
import { TILE_SIZE } from "./tiles.js";

// -- std140 blocks (offsets: shaders/ubo/*.glsl) ----------------------------------------------
export function sharedConfig(overrides = {}) {
  const s = 1 / Math.sqrt(3);
  const v = {
    sun_light: [1, 1, 1, 0.25], sun_light_dir: [s, -s, -s, 0], amb_light: [1, 1, 1, 0.5],
    material_color: [0.5, 0.5, 0.5, 0], material_light_response: [1.5, 3.0, 0.0, 32.0],
    curtain_settings: [1, 0, 150, 0], overlay_strength: 0.5, ssao_falloff_to_value: 0.5,
    // uints from offset 112; phong on as RenderSettings (the UBO default 0 shows no relief)
    phong_enabled: 1, wireframe_mode: 0, normal_mode: 1, overlay_mode: 0, overlay_postshading_enabled: 0,
    ssao_enabled: 0, ssao_kernel: 32, ssao_range_check: 1, ssao_blur_kernel_size: 1,
    height_lines_enabled: 0, csm_enabled: 0, overlay_shadowmaps_enabled: 0, ...overrides,
  };
  const buf = new ArrayBuffer(160), f = new Float32Array(buf), u = new Uint32Array(buf);
  ["sun_light", "sun_light_dir", "amb_light", "material_color", "material_light_response", "curtain_settings"]
    .forEach((name, i) => f.set(v[name], i * 4));
  f[24] = v.overlay_strength;
  f[25] = v.ssao_falloff_to_value;
  ["phong_enabled", "wireframe_mode", "normal_mode", "overlay_mode", "overlay_postshading_enabled",
    "ssao_enabled", "ssao_kernel", "ssao_range_check", "ssao_blur_kernel_size", "height_lines_enabled",
    "csm_enabled", "overlay_shadowmaps_enabled"].forEach((name, i) => { u[28 + i] = v[name]; });
  return buf;
}

export function cameraConfig(values) {
  const f = new Float32Array(104);     // 416 bytes
  f.set(values.position, 0);
  ["view", "proj", "view_proj", "inv_view_proj", "inv_view", "inv_proj"]
    .forEach((name, i) => f.set(columnMajor(values[name]), 4 + i * 16));
  f.set(values.viewport_size, 100);
  return f;
}

export function shadowConfig() {
  const f = new Float32Array(88);      // 352 bytes: identity matrices, the default planes
  for (let m = 0; m < 4; m++) for (let i = 0; i < 4; i++) f[m * 16 + i * 5] = 1;
  [1, 2000, 4000, 10000, 100000].forEach((p, i) => { f[64 + i * 4] = p; });
  f.set([4096, 4096], 84);
  return f;
}

// the original's index strip (passes_geometry.surface_quads_with_curtains): 8960 indices
export function tileIndices(n = TILE_SIZE) {
  const out = [];
  for (let row = 0; row < n - 1; row++) {
    for (let col = 0; col < n; col++) out.push(col + row * n, col + (row + 1) * n);
    out.push((row + 1) * n + n - 1, (row + 1) * n);
  }
  out.length -= 2;
  const border = [];
  for (let row = n - 1; row > 0; row--) border.push([row, n - 1]);
  for (let col = n - 1; col > 0; col--) border.push([0, col]);
  for (let row = 0; row < n - 1; row++) border.push([row, 0]);
  for (let col = 0; col < n - 1; col++) border.push([n - 1, col]);
  let curtain = n * n;
  for (const [row, col] of border) out.push(col + row * n, curtain++);
  out.push((n - 1) * n + n - 1, n * n);
  return new Uint16Array(out);
}
