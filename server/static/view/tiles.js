// tiles.js: which tiles to draw (a port of renderer/scene/selection.py) and their height PNGs.
//
// Selection: from the root 0/0/0 a tile is refined, largest screen-space error first, while its
// zoom is below maxZoom, its box meets the view frustum and its projected size
// screenScale * sqrt(2) * width / 256 / distance is at least 1 / quality pixels; the leaves in the
// frustum are drawn, sorted by the 2D distance from the camera to their south-west corner. Boxes
// take the full height range of the encoding (0 .. 8191.875 m): no tile source tells the browser
// its heights, so the box never culls a visible tile.
// Unlike the desktop renderer (which has its tiles at once), a tile is refined only once its own
// heights are loaded and not all four of its children are known to be missing (404): the view
// refines level by level, and the zoom where a DEM ends (its max zoom) is found by asking.
// Missing children of a loaded tile that has others stay holes: no data there (DEM coverage).
//
// Height tiles: GET tiles/{z}/{x}/{y}.png (TMS y), 65 x 65 RGB, raw = R * 256 + G (1/8 m), row 0
// north; legacy 64 x 64 tiles get their last row and column repeated (as passes_geometry.py).
// B is our no-data flag (the original writes B = 0 and ignores it): B != 0 where the height was
// extrapolated over no data or clamped beyond the DEM's edge (serve --dem, cli.py tiles); such a
// tile decodes with a `nodata` mask (1 = no data) that render.js uploads as the G of an RG16UI
// height texture (the ES tile shaders discard there); all-valid tiles have nodata = null (R16UI).
// Below: the height apron's ring (apron.py, used by apron.js) and the ground plane's height
// beyond the data (passes_geometry.py cut_heights / ground_height, used by render.js).

import { ORIGIN_SHIFT, latitudeOfY } from "./camera.js";

export const TILE_SIZE = 65;
const MAX_HEIGHT = 65535 / 8;
const ORTHO_TILE_SIZE = 256;

export const tileKey = (t) => `${t.z}/${t.x}/${t.y}`;
export const tileWidth = (z) => 2.0 * ORIGIN_SHIFT / 2 ** z;

export function tileBounds(t) {
  const w = tileWidth(t.z);
  const xmin = -ORIGIN_SHIFT + t.x * w, ymin = -ORIGIN_SHIFT + t.y * w;
  return [xmin, ymin, xmin + w, ymin + w];
}

export function children(t) {   // south-west, south-east, north-west, north-east
  const z = t.z + 1, x = t.x * 2, y = t.y * 2;
  return [{ z, x, y }, { z, x: x + 1, y }, { z, x, y: y + 1 }, { z, x: x + 1, y: y + 1 }];
}

// canRefine(tile) -> whether the tile may be split (its data loaded, children not all missing)
export function selectTiles(camera, { quality = 0.5, maxZoom = 18, maxTiles = 512, canRefine = () => true } = {}) {
  const threshold = 1.0 / quality;
  const planes = camera.frustumPlanes();
  const [ex, ey, ez] = camera.position;
  const pxScale = camera.screenScale() * Math.SQRT2 / ORTHO_TILE_SIZE;
  const cosLat = (y) => Math.cos(latitudeOfY(y) * Math.PI / 180.0);

  function examine(t) {
    const [x0, y0, x1, y1] = tileBounds(t);
    const ca = cosLat(y0), cb = cosLat(y1);
    const cosEq = y0 < 0 && 0 < y1 ? 1.0 : Math.max(ca, cb);
    const z0 = 0.0 / cosEq, z1 = MAX_HEIGHT / Math.min(ca, cb);
    const rx0 = x0 - ex, ry0 = y0 - ey, rz0 = z0 - ez, rx1 = x1 - ex, ry1 = y1 - ey, rz1 = z1 - ez;
    let visible = true;
    for (const [a, b, c, d] of planes) {
      if (a * (a >= 0 ? rx1 : rx0) + b * (b >= 0 ? ry1 : ry0) + c * (c >= 0 ? rz1 : rz0) + d < 0) {
        visible = false;
        break;
      }
    }
    const dx = Math.max(rx0, 0, -rx1), dy = Math.max(ry0, 0, -ry1), dz = Math.max(rz0, 0, -rz1);
    const distance = Math.sqrt(dx * dx + dy * dy + dz * dz);
    const error = distance === 0 ? Infinity : pxScale * (x1 - x0) / distance;
    return { tile: t, visible, error, sw: [x0, y0] };
  }

  const queue = [examine({ z: 0, x: 0, y: 0 })];
  const drawn = [];
  let culled = 0;
  while (queue.length) {
    let best = 0;
    for (let i = 1; i < queue.length; i++) if (queue[i].error > queue[best].error) best = i;
    const item = queue.splice(best, 1)[0];
    const t = item.tile;
    const wants = t.z < maxZoom && item.visible && item.error >= threshold;
    if (wants && canRefine(t) && drawn.length + culled + queue.length + 4 <= maxTiles) {
      for (const child of children(t)) queue.push(examine(child));
      continue;
    }
    if (item.visible) drawn.push(item); else culled++;
  }
  const key = (item) => Math.hypot(item.sw[0] - ex, item.sw[1] - ey);
  drawn.sort((a, b) => key(a) - key(b));
  return drawn.map((item) => item.tile);
}

// -- decoding ---------------------------------------------------------------------------------
// hypsometric tint (renderer/terrain/albedo.py): the albedo where there is no ortho photo
const STOPS = [[0, [72, 118, 62]], [300, [112, 148, 82]], [800, [168, 172, 106]], [1400, [176, 146, 98]],
  [2000, [142, 112, 88]], [2600, [150, 146, 142]], [3200, [236, 236, 240]]];

function tint(metres, out, k) {
  let i = 0;
  while (i < STOPS.length - 1 && metres > STOPS[i + 1][0]) i++;
  if (i === STOPS.length - 1 || metres <= STOPS[0][0]) {
    const c = STOPS[metres <= STOPS[0][0] ? 0 : STOPS.length - 1][1];
    out[k] = c[0]; out[k + 1] = c[1]; out[k + 2] = c[2];
  } else {
    const [h0, c0] = STOPS[i], [h1, c1] = STOPS[i + 1];
    const f = (metres - h0) / (h1 - h0);
    for (let j = 0; j < 3; j++) out[k + j] = Math.round(c0[j] + (c1[j] - c0[j]) * f);
  }
  out[k + 3] = 255;
}

// RGBA bytes (w x h, rows from the top) -> { raw: Uint16Array 65 x 65, albedo: Uint8Array RGBA,
// nodata: Uint8Array 65 x 65 (1 where B != 0) or null when every sample is valid, range: metres }
export function decodeHeights(rgba, w, h) {
  if (w !== h || (w !== TILE_SIZE && w !== TILE_SIZE - 1)) {
    throw new Error(`height tile is ${w} x ${h}, expected 65 x 65 (or legacy 64 x 64)`);
  }
  const n = TILE_SIZE, raw = new Uint16Array(n * n), albedo = new Uint8Array(n * n * 4);
  const nodata = new Uint8Array(n * n);
  let lo = Infinity, hi = -Infinity, flagged = 0;
  for (let row = 0; row < n; row++) {
    for (let col = 0; col < n; col++) {
      const src = (Math.min(row, h - 1) * w + Math.min(col, w - 1)) * 4;
      const value = rgba[src] * 256 + rgba[src + 1];
      raw[row * n + col] = value;
      tint(value / 8, albedo, (row * n + col) * 4);
      lo = Math.min(lo, value); hi = Math.max(hi, value);
      if (rgba[src + 2] !== 0) { nodata[row * n + col] = 1; flagged++; }
    }
  }
  return { raw, albedo, nodata: flagged ? nodata : null, range: [lo / 8, hi / 8] };
}

// -- the height apron (renderer/terrain/apron.py) ------------------------------------------------
// A tile's normals at its borders need the neighbour's next row / column: the height texture is
// (N + 2) x (N + 2) with a one-texel ring from the four same-zoom neighbours (TMS: north = y + 1;
// x wraps, y does not), or where one is missing (404, outside the data) the tile's own edge
// extrapolated (2 h[edge] - h[edge - 1], clamped to 0..65535); the corners hold the edge corner.
export const APRON_SIZE = TILE_SIZE + 2;

export function neighbourIds(t) {      // {north, south, east, west}: a tile id or null
  const n = 2 ** t.z;
  return {
    north: t.y + 1 < n ? { z: t.z, x: t.x, y: t.y + 1 } : null,
    south: t.y > 0 ? { z: t.z, x: t.x, y: t.y - 1 } : null,
    east: n > 1 ? { z: t.z, x: (t.x + 1) % n, y: t.y } : null,
    west: n > 1 ? { z: t.z, x: (t.x - 1 + n) % n, y: t.y } : null,
  };
}

// raw: Uint16Array N x N (row 0 north); neighbours: {side: Uint16Array N x N | null} -> (N + 2)^2
export function withApron(raw, neighbours) {
  const n = TILE_SIZE, m = APRON_SIZE, out = new Uint16Array(m * m);
  const at = (a, row, col) => a[row * n + col];
  const extrapolate = (edge, inner) => Math.min(65535, Math.max(0, 2 * edge - inner));
  for (let row = 0; row < n; row++) out.set(raw.subarray(row * n, row * n + n), (row + 1) * m + 1);
  const { north, south, east, west } = neighbours;
  for (let i = 0; i < n; i++) {
    out[i + 1] = north ? at(north, n - 2, i) : extrapolate(at(raw, 0, i), at(raw, 1, i));
    out[(m - 1) * m + i + 1] = south ? at(south, 1, i) : extrapolate(at(raw, n - 1, i), at(raw, n - 2, i));
    out[(i + 1) * m + m - 1] = east ? at(east, i, 1) : extrapolate(at(raw, i, n - 1), at(raw, i, n - 2));
    out[(i + 1) * m] = west ? at(west, i, n - 2) : extrapolate(at(raw, i, 0), at(raw, i, 1));
  }
  out[0] = raw[0]; out[m - 1] = raw[n - 1];
  out[(m - 1) * m] = raw[(n - 1) * n]; out[m * m - 1] = raw[n * n - 1];
  return out;
}

// a tile's N x N no-data flags -> (N + 2)^2, the ring taking the nearest edge sample's flag
export function apronFlags(flags) {
  const n = TILE_SIZE, m = APRON_SIZE, out = new Uint8Array(m * m);
  for (let row = 0; row < m; row++) {
    const r = Math.min(n - 1, Math.max(0, row - 1));
    for (let col = 0; col < m; col++) out[row * m + col] = flags[r * n + Math.min(n - 1, Math.max(0, col - 1))];
  }
  return out;
}

// -- the ground beyond the data (passes_geometry.py cut_heights / ground_height) ----------------
const heightScale = (y) => 1.0 / Math.cos(latitudeOfY(y) * Math.PI / 180.0);   // world z per metre

// world z of a tile's valid samples beside a no-data one (4-neighbours), and its median height
// (world z at the tile's centre row); decoded: decodeHeights' result
export function groundSamples(t, decoded) {
  const n = TILE_SIZE, { raw, nodata } = decoded;
  const step = tileWidth(t.z) / (n - 1);
  const cut = [];
  if (nodata) {
    for (let row = 0; row < n; row++) {
      const y = -ORIGIN_SHIFT + ((t.y + 1) * (n - 1) - row) * step, scale = heightScale(y);
      for (let col = 0; col < n; col++) {
        const i = row * n + col;
        if (nodata[i]) continue;
        if ((row > 0 && nodata[i - n]) || (row < n - 1 && nodata[i + n]) ||
            (col > 0 && nodata[i - 1]) || (col < n - 1 && nodata[i + 1])) cut.push(raw[i] / 8 * scale);
      }
    }
  }
  const [, ymin, , ymax] = tileBounds(t);
  return { cut: Float64Array.from(cut), median: median(Array.from(raw, (v) => v / 8)) * heightScale(0.5 * (ymin + ymax)) };
}

function median(values) {             // numpy's: the mean of the middle two of an even count
  const s = Float64Array.from(values).sort(), k = s.length >> 1;
  return s.length % 2 ? s[k] : 0.5 * (s[k - 1] + s[k]);
}

// the plane's world z (atmosphere_bg.frag ground_height): the median of the drawn tiles' cut below
// the camera (all of it if none is below), else the median of their medians, else 0; at most
// 1 m below the camera
export function groundHeight(samples, cameraZ) {
  const cut = samples.flatMap((s) => Array.from(s.cut));
  let height = 0.0;
  if (cut.length) {
    const below = cut.filter((h) => h < cameraZ);
    height = median(below.length ? below : cut);
  } else if (samples.length) {
    height = median(samples.map((s) => s.median));
  }
  return Math.min(height, cameraZ - 1.0);
}
