// shadows.js: the ray-marched shadows' heightmap (SHADOW_RAYMARCH, shaders/heightfield_shadow.glsl
// in compose), a port of renderer/gpu/shadowing.py HeightmapBuilder:
//
// the frame's drawn tiles resampled (bilinear on each tile's 65 x 65 grid, coarse zooms first so
// the finest tile wins) into one N x N grid of camera-relative world z (alt / cos(lat) minus the
// camera's z, as tile_geometry.glsl) over the tiles' union, clamped to MAX_HALF_EXTENT around the
// camera, square cells, row 0 = north; cells no tile covers get the lowest height. Uploaded as
// R32F, NEAREST (the shader filters by hand) at compose's texin_heightmap (unit 11), with the
// uniforms heightmap_bounds and heightmap_max_z. Kept while the tiles, the size and the camera
// position (to the millimetre) stay the same. Cascaded shadow maps are not drawn by this page.

import { latitudeOfY } from "./camera.js";
import { TILE_SIZE, tileBounds } from "./tiles.js";

export const MAX_HALF_EXTENT = 120000.0;

// tiles: [{z, x, y, raw (Uint16Array 65 x 65, 1/8 m, row 0 north)}]; eye: camera position.
// -> {grid: Float32Array size * size (row 0 north), bounds: [xmin, ymin, xmax, ymax] camera-relative,
//     maxZ}; the arithmetic in float64 in the order of shadowing.py build_grid
export function buildHeightmap(tiles, eye, size, maxHalfExtent = MAX_HALF_EXTENT) {
  const all = tiles.map((t) => tileBounds(t));
  const r = maxHalfExtent;
  const xmin = Math.max(Math.min(...all.map((b) => b[0])), eye[0] - r);
  const ymin0 = Math.max(Math.min(...all.map((b) => b[1])), eye[1] - r);
  const xmax0 = Math.min(Math.max(...all.map((b) => b[2])), eye[0] + r);
  const ymax = Math.min(Math.max(...all.map((b) => b[3])), eye[1] + r);
  const side = Math.max(xmax0 - xmin, ymax - ymin0);     // square cells: the shader uses one size
  const xmax = xmin + side, ymin = ymax - side;
  const xs = new Float64Array(size), ys = new Float64Array(size);
  for (let i = 0; i < size; i++) {
    xs[i] = xmin + (xmax - xmin) * i / (size - 1);
    ys[i] = ymax - (ymax - ymin) * i / (size - 1);
  }
  const grid = new Float64Array(size * size).fill(NaN);
  const n = TILE_SIZE - 1;
  const order = tiles.map((t, i) => i).sort((a, b) => tiles[a].z - tiles[b].z);   // stable, as sorted()
  for (const i of order) {
    const b = all[i], h = tiles[i].raw;
    const cols = [], rows = [];
    for (let c = 0; c < size; c++) if (xs[c] >= b[0] && xs[c] <= b[2]) cols.push(c);
    for (let k = 0; k < size; k++) if (ys[k] >= b[1] && ys[k] <= b[3]) rows.push(k);
    if (!cols.length || !rows.length) continue;
    const c0 = new Int32Array(cols.length), fc = new Float64Array(cols.length);
    cols.forEach((c, j) => {
      const g = (xs[c] - b[0]) / (b[2] - b[0]) * n;
      c0[j] = Math.min(Math.max(Math.floor(g), 0), n - 1);
      fc[j] = g - c0[j];
    });
    for (const k of rows) {
      const g = (b[3] - ys[k]) / (b[3] - b[1]) * n;
      const r0 = Math.min(Math.max(Math.floor(g), 0), n - 1), fr = g - r0;
      const top = r0 * TILE_SIZE, bottom = (r0 + 1) * TILE_SIZE;
      for (let j = 0; j < cols.length; j++) {
        const c = c0[j], f = fc[j];
        const upper = (h[top + c] / 8) * (1 - f) + (h[top + c + 1] / 8) * f;
        const lower = (h[bottom + c] / 8) * (1 - f) + (h[bottom + c + 1] / 8) * f;
        grid[k * size + cols[j]] = upper * (1 - fr) + lower * fr;
      }
    }
  }
  let lowest = Infinity;
  for (const v of grid) if (v < lowest) lowest = v;     // NaN compares false
  if (lowest === Infinity) lowest = 0.0;
  const out = new Float32Array(size * size);
  let maxZ = -Infinity;
  for (let k = 0; k < size; k++) {
    const scale = 1.0 / Math.cos(latitudeOfY(ys[k]) * Math.PI / 180);
    for (let c = 0; c < size; c++) {
      const v = grid[k * size + c];
      const z = (Number.isNaN(v) ? lowest : v) * scale - eye[2];
      out[k * size + c] = z;
      if (z > maxZ) maxZ = z;
    }
  }
  return { grid: out, bounds: [xmin - eye[0], ymin - eye[1], xmax - eye[0], ymax - eye[1]], maxZ };
}

export class HeightmapShadows {
  constructor(renderer) {
    this.renderer = renderer;
    this.texture = null;
    this.size = 0;
    this.key = null;
    this.bounds = [0, 0, 1, 1];
    this.maxZ = 0;
    this.builds = 0;
    this.buildMs = 0;
  }

  // tiles: the frame's drawn tiles [{z, x, y, key}]; returns compose's texin_heightmap
  update(tiles, eye, size) {
    const r = this.renderer, gl = r.gl;
    const drawn = tiles.filter((t) => r.tiles.has(t.key));
    const key = `${size}|${eye.map((v) => v.toFixed(3)).join(",")}|${drawn.map((t) => t.key).join(" ")}`;
    if (key === this.key && this.texture) return this.texture;
    if (!drawn.length) return this.texture;
    const t0 = performance.now();
    const built = buildHeightmap(drawn.map((t) => ({ z: t.z, x: t.x, y: t.y, raw: r.tiles.get(t.key).raw })), eye, size);
    if (!this.texture || this.size !== size) {
      if (this.texture) gl.deleteTexture(this.texture);
      this.texture = r.texture(gl.R32F, size, size, gl.RED, gl.FLOAT, gl.NEAREST);
      this.size = size;
    }
    gl.bindTexture(gl.TEXTURE_2D, this.texture);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, size, size, gl.RED, gl.FLOAT, built.grid);   // row 0 north, as the desktop's
    gl.bindTexture(gl.TEXTURE_2D, null);
    this.bounds = built.bounds;
    this.maxZ = built.maxZ;
    this.key = key;
    this.builds++;
    this.buildMs = performance.now() - t0;
    return this.texture;
  }

  // compose's uniforms (set on its program before the pass)
  setUniforms(compose) {
    const gl = this.renderer.gl;
    const bounds = compose.loc("heightmap_bounds"), maxZ = compose.loc("heightmap_max_z");
    if (bounds) gl.uniform4f(bounds, ...this.bounds);
    if (maxZ) gl.uniform1f(maxZ, this.maxZ);
  }

  summary() {
    return { size: this.texture ? this.size : 0, builds: this.builds, buildMs: this.buildMs,
             bounds: this.bounds, maxZ: this.maxZ };
  }

  release() {
    if (this.texture) this.renderer.gl.deleteTexture(this.texture);
    this.texture = null;
    this.key = null;
    this.size = 0;
  }
}
