// cascades.js: cascaded shadow maps (shadows.original / shadows.fixed: CSM_ENABLED, csm.glsl in
// compose), a port of renderer/gpu/shadows.py (cascade fitting), shadowing.py cascades_needed
// (csm_skip_empty) and pipeline.py _shadows:
//
// per cascade i, the camera frustum slice between CASCADE_PLANES[i] and [i + 1] (its 8 corners,
// camera-relative) fitted by an orthographic light box looking along sun_light_dir (the UBO's
// float32 value), its depth range stretched x10 so occluders in front of the slice still cast;
// the shadowmap program draws the frame's tiles into one D32F map per cascade (NEAREST, compare
// mode off: csm.glsl reads the depth in .r), compose reads them as shadow_map_0..3 at units 6..9
// (render.js UNIT, pipeline.py SHADOW_UNIT0).
// csm_skip_empty (shadows.fixed): a cascade no tile box (bounds, height range, the 150 m curtain)
// reaches into is not drawn: no pixel looks it up.

import { invert, latitudeOfY, matMul, perspective } from "./camera.js";
import { TILE_SIZE, tileBounds } from "./tiles.js";

export const CASCADE_PLANES = [1.0, 2000.0, 4000.0, 10000.0, 100000.0];
const Z_STRETCH = 10.0;
const CURTAIN_DEPTH = 150.0;
const UNIT_HEIGHT = 0;

const sub3 = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const cross3 = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const unit3 = (a) => { const n = Math.hypot(a[0], a[1], a[2]); return [a[0] / n, a[1] / n, a[2] / n]; };

function lookAlong(direction) {          // rotation looking along direction (row-major 4 x 4)
  const forward = unit3(direction);
  const up = Math.abs(forward[2]) < 0.999 ? [0, 0, 1] : [0, 1, 0];
  const right = unit3(cross3(forward, up));
  const u = cross3(right, forward);
  return [right[0], right[1], right[2], 0, u[0], u[1], u[2], 0, -forward[0], -forward[1], -forward[2], 0, 0, 0, 0, 1];
}

function ortho(left, right, bottom, top, near, far) {
  return [2 / (right - left), 0, 0, -(right + left) / (right - left),
    0, 2 / (top - bottom), 0, -(top + bottom) / (top - bottom),
    0, 0, -2 / (far - near), -(far + near) / (far - near),
    0, 0, 0, 1];
}

// (8) camera-relative corners of the frustum between near and far
export function sliceCorners(camera, near, far) {
  const inv = invert(matMul(perspective(camera.fovDeg, camera.viewport[0] / camera.viewport[1], near, far),
                            camera.viewRotation()));
  const out = [];
  for (const x of [-1, 1]) for (const y of [-1, 1]) for (const z of [-1, 1]) {
    const p = [0, 1, 2, 3].map((r) => inv[r * 4] * x + inv[r * 4 + 1] * y + inv[r * 4 + 2] * z + inv[r * 4 + 3]);
    out.push([p[0] / p[3], p[1] / p[3], p[2] / p[3]]);
  }
  return out;
}

export function cascadeMatrix(camera, lightDir, near, far) {
  const corners = sliceCorners(camera, near, far);
  const view = lookAlong(lightDir.slice(0, 3));
  const mean = [0, 1, 2].map((k) => corners.reduce((s, c) => s + c[k], 0) / corners.length);
  for (let r = 0; r < 3; r++) view[r * 4 + 3] = -(view[r * 4] * mean[0] + view[r * 4 + 1] * mean[1] + view[r * 4 + 2] * mean[2]);
  const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (const c of corners) {
    for (let r = 0; r < 3; r++) {
      const v = view[r * 4] * c[0] + view[r * 4 + 1] * c[1] + view[r * 4 + 2] * c[2] + view[r * 4 + 3];
      lo[r] = Math.min(lo[r], v);
      hi[r] = Math.max(hi[r], v);
    }
  }
  const minZ = lo[2] < 0 ? lo[2] * Z_STRETCH : lo[2] / Z_STRETCH;
  const maxZ = hi[2] < 0 ? hi[2] / Z_STRETCH : hi[2] * Z_STRETCH;
  return matMul(ortho(lo[0], hi[0], lo[1], hi[1], -maxZ, -minZ), view);
}

// the shadow_config block (std140, 352 bytes): light matrices (unused cascades: identity), planes, size
export function shadowConfigBlock(camera, lightDir, cascades, mapSize) {
  const f = new Float32Array(88);
  for (let i = 0; i < 4; i++) {
    const m = i < cascades ? cascadeMatrix(camera, lightDir, CASCADE_PLANES[i], CASCADE_PLANES[i + 1])
      : [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
    for (let r = 0; r < 4; r++) for (let c = 0; c < 4; c++) f[i * 16 + c * 4 + r] = m[r * 4 + c];   // column-major
  }
  CASCADE_PLANES.forEach((p, i) => { f[64 + i * 4] = p; });
  f[84] = mapSize;
  f[85] = mapSize;
  return f;
}

const heightRanges = new WeakMap();       // raw heights -> [lo, hi] metres
function heightRange(raw) {
  let hit = heightRanges.get(raw);
  if (!hit) {
    let lo = Infinity, hi = -Infinity;
    for (let i = 0; i < TILE_SIZE * TILE_SIZE; i++) { lo = Math.min(lo, raw[i]); hi = Math.max(hi, raw[i]); }
    hit = [lo / 8, hi / 8];
    heightRanges.set(raw, hit);
  }
  return hit;
}

// per cascade: does any tile box reach into its view-depth slice? tiles: [{z, x, y, raw}]
export function cascadesNeeded(camera, tiles, cascades) {
  if (!tiles.length) return new Array(cascades).fill(false);
  const rot = camera.viewRotation(), eye = camera.position;
  const near = [], far = [];
  for (const t of tiles) {
    const b = tileBounds(t), [lo, hi] = heightRange(t.raw);
    const scale = 1.0 / Math.cos(latitudeOfY(0.5 * (b[1] + b[3])) * Math.PI / 180);
    const box = [[b[0], b[1], lo * scale - CURTAIN_DEPTH], [b[2], b[3], hi * scale]].map((p) => sub3(p, eye));
    let dmin = Infinity, dmax = -Infinity;
    for (const i of [0, 1]) for (const j of [0, 1]) for (const k of [0, 1]) {
      const p = [box[i][0], box[j][1], box[k][2]];
      const depth = -(rot[8] * p[0] + rot[9] * p[1] + rot[10] * p[2]);
      dmin = Math.min(dmin, depth);
      dmax = Math.max(dmax, depth);
    }
    near.push(dmin);
    far.push(dmax);
  }
  return Array.from({ length: cascades }, (_, i) =>
    near.some((n, k) => far[k] >= CASCADE_PLANES[i] && n < CASCADE_PLANES[i + 1]));
}

export class ShadowCascades {
  constructor(renderer) {
    this.renderer = renderer;
    this.maps = [];                // [{texture, fbo}] one per cascade
    this.size = 0;
    this.drawn = 0;                // cascades drawn in the last frame
  }

  ensure(size, cascades) {
    if (this.size === size && this.maps.length === cascades) return;
    this.release();
    const r = this.renderer, gl = r.gl;
    for (let i = 0; i < cascades; i++) {
      const texture = r.texture(gl.DEPTH_COMPONENT32F, size, size, gl.DEPTH_COMPONENT, gl.FLOAT, gl.NEAREST);
      const fbo = gl.createFramebuffer();
      gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
      gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.TEXTURE_2D, texture, 0);
      gl.drawBuffers([gl.NONE]);
      gl.readBuffer(gl.NONE);
      this.maps.push({ texture, fbo });
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    this.size = size;
  }

  // the cascades for a frame: the UBO, then the shadowmap program into each map needed;
  // returns {shadow_map_i: texture}. settings: {cascades, mapSize, skipEmpty, lightDir}
  draw(camera, tiles, settings) {
    const r = this.renderer, gl = r.gl, prog = r.programs.shadowmap;
    this.ensure(settings.mapSize, settings.cascades);
    r.upload("shadow_config", shadowConfigBlock(camera, settings.lightDir, settings.cascades, settings.mapSize));
    const drawable = tiles.filter((t) => r.tiles.has(t.key)).map((t) => ({ ...t, raw: r.tiles.get(t.key).raw }));
    const needed = settings.skipEmpty ? cascadesNeeded(camera, drawable, settings.cascades)
      : new Array(settings.cascades).fill(true);
    this.drawn = 0;
    if (prog) {
      gl.useProgram(prog.program);
      gl.bindVertexArray(r.vao);
      gl.uniform1i(prog.loc("height_texture"), UNIT_HEIGHT);
      const boundsLoc = prog.loc("tile_bounds"), layerLoc = prog.loc("current_layer");
      const [cx, cy] = camera.position;
      gl.enable(gl.DEPTH_TEST);
      gl.depthFunc(gl.LESS);
      gl.depthMask(true);
      this.maps.forEach((map, layer) => {
        if (!needed[layer]) return;
        gl.bindFramebuffer(gl.FRAMEBUFFER, map.fbo);
        gl.viewport(0, 0, this.size, this.size);
        gl.clearBufferfv(gl.DEPTH, 0, [1]);
        gl.uniform1i(layerLoc, layer);
        for (const t of drawable) {
          gl.activeTexture(gl.TEXTURE0 + UNIT_HEIGHT);
          gl.bindTexture(gl.TEXTURE_2D, r.tiles.get(t.key).heights);
          const b = tileBounds(t);                   // minus the camera in float64 first
          gl.uniform4f(boundsLoc, b[0] - cx, b[1] - cy, b[2] - cx, b[3] - cy);
          gl.drawElements(gl.TRIANGLE_STRIP, r.indices.length, gl.UNSIGNED_SHORT, 0);
        }
        this.drawn++;
      });
      gl.disable(gl.DEPTH_TEST);
      gl.bindVertexArray(null);
      gl.activeTexture(gl.TEXTURE0 + UNIT_HEIGHT);
      gl.bindTexture(gl.TEXTURE_2D, null);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    }
    return Object.fromEntries(this.maps.map((m, i) => [`shadow_map_${i}`, m.texture]));
  }

  summary() {
    return { size: this.size, cascades: this.maps.length, drawn: this.drawn };
  }

  release() {
    const gl = this.renderer.gl;
    for (const m of this.maps) { gl.deleteFramebuffer(m.fbo); gl.deleteTexture(m.texture); }
    this.maps = [];
    this.size = 0;
  }
}
