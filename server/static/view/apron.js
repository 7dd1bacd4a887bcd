// apron.js: the height apron in /view, as the desktop's TileTextures builds it
// (renderer/terrain/apron.py, passes_geometry.py): the normals at a tile's borders need its
// same-zoom neighbours' next row / column, so each drawn tile's four neighbours are fetched too
// (heights only; drawn only if selected themselves), and once all four are known (their heights,
// or none: a 404 / 204, outside the source's bounds, beyond the poles) the tile's height texture
// is made again (N + 2)^2 with the ring (tiles.js withApron: a missing neighbour's side is the
// edge extrapolated). Until then the tile draws 65 x 65 (clamped, one-sided differences at the
// borders, as the original), so nothing waits for the apron but `ready` does.

import { apronFlags, neighbourIds, tileKey, withApron } from "./tiles.js";

export class ApronBook {
  constructor() {
    // tile key -> Uint16Array N x N raw heights, or null (no tile there); kept as long as the page
    // keeps its tiles' textures (8.4 KB each)
    this.heights = new Map();
    this.drawn = new Map();      // tile key -> {tile, decoded}: loaded tiles still without an apron
  }

  // a drawn tile loaded (decodeHeights' result): its heights serve its neighbours too; returns
  // the neighbour tiles whose heights are not known yet (to fetch)
  loaded(tile, decoded) {
    this.known(tile, decoded.raw);
    this.drawn.set(tileKey(tile), { tile, decoded });
    return Object.values(neighbourIds(tile)).filter((t) => t && !this.heights.has(tileKey(t)));
  }

  known(tile, raw) {             // a neighbour's heights, or null where there is no tile
    this.heights.set(tileKey(tile), raw);
  }

  // drawn tiles whose four neighbours are known: [{key, texels, flags}] (N + 2)^2, each once
  take() {
    const out = [];
    for (const [key, { tile, decoded }] of this.drawn) {
      const sides = neighbourIds(tile), neighbours = {};
      let complete = true;
      for (const [side, t] of Object.entries(sides)) {
        if (t === null) { neighbours[side] = null; continue; }
        const k = tileKey(t);
        if (!this.heights.has(k)) { complete = false; break; }
        neighbours[side] = this.heights.get(k);
      }
      if (!complete) continue;
      out.push({ key, texels: withApron(decoded.raw, neighbours),
                 flags: decoded.nodata ? apronFlags(decoded.nodata) : null });
      this.drawn.delete(key);
    }
    return out;
  }

  get waiting() { return this.drawn.size; }   // loaded tiles still drawn without their apron
}
