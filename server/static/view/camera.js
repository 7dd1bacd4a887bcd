// camera.js: Web Mercator world space, the camera (camera-relative matrices) and the URL state.
//
// Ports of renderer/terrain/geo.py (lat/lon/alt -> world, z = alt / cos(lat)), renderer/scene/
// camera.py (axes, perspective, view rotation only: the GPU gets camera-relative positions) and
// the campos / lookat keys of renderer/scene/urlstate.py (lat_lon_alt, true metres).
// Matrices are row-major arrays of 16 numbers, maths convention (M v, M[row * 4 + col]);
// `columnMajor` turns one into the std140 / GL order. Every number here is a float64.

export const EARTH_RADIUS = 6378137.0;
export const ORIGIN_SHIFT = Math.PI * EARTH_RADIUS;

export function latLonAltToWorld(lat, lon, alt) {
  const x = (lon + 180.0) * (ORIGIN_SHIFT / 180.0) - ORIGIN_SHIFT;
  const y = ORIGIN_SHIFT * Math.log(Math.tan(Math.PI / 4.0 + (lat * Math.PI / 180.0) / 2.0)) / Math.PI;
  const z = alt / Math.abs(Math.cos(lat * Math.PI / 180.0));
  return [x, y, z];
}

export function latitudeOfY(y) {
  return 2.0 * (Math.atan(Math.exp(y * Math.PI / ORIGIN_SHIFT)) - Math.PI / 4.0) * 180.0 / Math.PI;
}

export function worldToLatLonAlt(p) {
  const lon = (p[0] + ORIGIN_SHIFT) / (ORIGIN_SHIFT / 180.0) - 180.0;
  const lat = latitudeOfY(p[1]);
  return [lat, lon, p[2] * Math.abs(Math.cos(lat * Math.PI / 180.0))];
}

// -- URL state (urlstate.py: campos / lookat = LAT_LON_ALT, true metres) ------------------------
const NUMBER = /^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$/;

export function decodePoint(key, text) {
  const parts = text.split("_");
  if (parts.length !== 3) throw new Error(`URL ${key}: want lat_lon_alt, got ${JSON.stringify(text)}`);
  const values = parts.map((p) => {
    if (!NUMBER.test(p) || !Number.isFinite(Number(p))) {
      throw new Error(`URL ${key}: ${JSON.stringify(p)} is not a decimal number`);
    }
    return Number(p);
  });
  const [lat, lon] = values;
  if (Math.abs(lat) > 90 || Math.abs(lon) > 180) {
    throw new Error(`URL ${key}: lat ${lat} / lon ${lon} outside [-90, 90] / [-180, 180]`);
  }
  return values;
}

export function encodePoint(point) {
  return `${point[0].toFixed(6)}_${point[1].toFixed(6)}_${point[2].toFixed(2)}`;
}

// presets.py "grossglockner": the point, the camera and look-at offsets in world units
const GROSSGLOCKNER = [47.07386676653372, 12.694470292406267, 3798.0];

export function defaultView() {
  const centre = latLonAltToWorld(...GROSSGLOCKNER);
  return { position: add(centre, [-300.0, -400.0, 100.0]), target: add(centre, [0.0, 0.0, -100.0]) };
}

// { position, target } from ?campos=&lookat= (either may be absent); throws on a malformed value
export function viewFromQuery(query) {
  const view = defaultView();
  const campos = query.get("campos"), lookat = query.get("lookat");
  if (campos !== null) {
    const forward = sub(view.target, view.position);
    view.position = latLonAltToWorld(...decodePoint("campos", campos));
    view.target = add(view.position, forward);   // keeps the default direction until lookat says
  }
  if (lookat !== null) view.target = latLonAltToWorld(...decodePoint("lookat", lookat));
  if (!(length(sub(view.target, view.position)) > 0)) throw new Error("URL: campos and lookat coincide");
  return view;
}

// -- vectors and matrices -----------------------------------------------------------------------
export const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
export const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
export const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
export const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
export const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
export const length = (a) => Math.sqrt(dot(a, a));
export const normalize = (a) => scale(a, 1.0 / length(a));

export function matMul(a, b) {
  const out = new Array(16).fill(0);
  for (let r = 0; r < 4; r++) {
    for (let c = 0; c < 4; c++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[r * 4 + k] * b[k * 4 + c];
      out[r * 4 + c] = s;
    }
  }
  return out;
}

export function transpose(m) {
  const out = new Array(16);
  for (let r = 0; r < 4; r++) for (let c = 0; c < 4; c++) out[c * 4 + r] = m[r * 4 + c];
  return out;
}

export function invert(m) {   // Gauss-Jordan with partial pivoting, float64
  const a = m.slice(), inv = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];
  for (let col = 0; col < 4; col++) {
    let pivot = col;
    for (let r = col + 1; r < 4; r++) if (Math.abs(a[r * 4 + col]) > Math.abs(a[pivot * 4 + col])) pivot = r;
    if (a[pivot * 4 + col] === 0) throw new Error("singular matrix");
    for (let c = 0; c < 4; c++) {
      [a[col * 4 + c], a[pivot * 4 + c]] = [a[pivot * 4 + c], a[col * 4 + c]];
      [inv[col * 4 + c], inv[pivot * 4 + c]] = [inv[pivot * 4 + c], inv[col * 4 + c]];
    }
    const d = a[col * 4 + col];
    for (let c = 0; c < 4; c++) { a[col * 4 + c] /= d; inv[col * 4 + c] /= d; }
    for (let r = 0; r < 4; r++) {
      if (r === col) continue;
      const f = a[r * 4 + col];
      for (let c = 0; c < 4; c++) { a[r * 4 + c] -= f * a[col * 4 + c]; inv[r * 4 + c] -= f * inv[col * 4 + c]; }
    }
  }
  return inv;
}

export const columnMajor = transpose;   // row-major maths -> GL's column-major order

// glm::perspective (right-handed, clip z -1..1)
export function perspective(fovDeg, aspect, near, far) {
  const f = 1.0 / Math.tan(fovDeg * Math.PI / 360.0);
  return [f / aspect, 0, 0, 0,
    0, f, 0, 0,
    0, 0, (far + near) / (near - far), 2.0 * far * near / (near - far),
    0, 0, -1, 0];
}

const WORLD_UP = [0, 0, 1], NORTH = [0, 1, 0];

export class Camera {
  constructor(position, target, viewport, fovDeg = 60.0, near = 1.0, far = 1e6) {
    this.position = position.slice();
    this.target = target.slice();
    this.viewport = viewport;           // [width, height] pixels
    this.fovDeg = fovDeg;
    this.near = near;
    this.far = far;
    const forward = normalize(sub(this.target, this.position));
    const up = Math.abs(dot(forward, WORLD_UP)) < 1.0 - 1e-12 ? WORLD_UP : NORTH;
    const right = normalize(cross(forward, up));
    this.right = right;
    this.up = cross(right, forward);
    this.forward = forward;
  }

  viewRotation() {   // rows: right, up, back; the camera sits at the origin
    const [r, u, f] = [this.right, this.up, this.forward];
    return [r[0], r[1], r[2], 0, u[0], u[1], u[2], 0, -f[0], -f[1], -f[2], 0, 0, 0, 0, 1];
  }

  projection() {
    return perspective(this.fovDeg, this.viewport[0] / this.viewport[1], this.near, this.far);
  }

  viewProjection() {
    return matMul(this.projection(), this.viewRotation());
  }

  // (6) planes [a, b, c, d] in camera-relative space, normals inwards: left right bottom top near far
  frustumPlanes() {
    const m = this.viewProjection();
    const row = (i) => m.slice(i * 4, i * 4 + 4);
    const [r0, r1, r2, r3] = [row(0), row(1), row(2), row(3)];
    const planes = [r0, r0, r1, r1, r2, r2].map((r, k) => r3.map((v, i) => (k % 2 ? v - r[i] : v + r[i])));
    return planes.map((p) => { const n = Math.hypot(p[0], p[1], p[2]); return p.map((v) => v / n); });
  }

  // pixels covered by worldSize at distance (the original's formula)
  screenScale() {
    return 0.5 * this.viewport[1] / Math.tan(this.fovDeg * Math.PI / 360.0);
  }

  // the camera_config block's values (std140 packing: render.js)
  cameraConfig() {
    const view = this.viewRotation(), proj = this.projection();
    const viewProj = matMul(proj, view);
    return {
      position: [...this.position, 1.0], view, proj, view_proj: viewProj,
      inv_view_proj: invert(viewProj), inv_view: transpose(view), inv_proj: invert(proj),
      viewport_size: this.viewport.slice(),
    };
  }
}
