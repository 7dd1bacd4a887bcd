// fetching.js: the /view page's tile fetches: the selected tiles' heights (GET
// tiles/{z}/{x}/{y}.png), each loaded tile's same-zoom neighbours' heights for its apron
// (apron.js), and where metadata.json names an `ortho` pattern, each loaded tile's photo; at most
// MAX_FETCHES in flight, in that order. The page owns one TileFetcher: it queues what a frame
// selects (want), draws what is loaded, and is ready once the fetcher is idle.
//
// Ortho photos: the albedo of a tile is its photo where the server has one (renderer/terrain/
// albedo.py), else the hypsometric tint of its heights (tiles.js). Once a height tile is loaded,
// its photo is asked for with the same TMS ids, with ?absent=204 where metadata.json's ortho_absent
// offers it (a 404 / 204: no photo, the tint stays; another
// failure: a console warning, the tint stays); height fetches go first, both share MAX_FETCHES.

import { children, decodeHeights, tileBounds, tileKey } from "./tiles.js";
import { ApronBook } from "./apron.js";

const MAX_FETCHES = 6;
const RETRY = "retry";

export class TileFetcher {
  // renderer: the page's Renderer (the textures); ortho: the counters the page shows
  // ({pattern, loaded, missing, failed}); requestFrame(): after each answer; fail(err): fatal
  constructor({ renderer, ortho, requestFrame, fail }) {
    this.renderer = renderer;
    this.ortho = ortho;
    this.requestFrame = requestFrame;
    this.fail = fail;
    this.loaded = new Set();             // tile keys with textures
    this.missing = new Set();            // tile keys answered 404 / 204
    this.pending = new Map();            // tile key -> tile, waiting or in flight
    this.orthoPending = new Map();       // tile key -> tile whose photo is waiting or in flight
    this.neighbourPending = new Map();   // tile key -> a loaded tile's neighbour whose heights are asked for
    this.aprons = new ApronBook();       // the loaded tiles' neighbours' heights (apron.js)
    this.orthoPattern = null;            // metadata.json's ortho pattern, relative ("ortho/{z}/{x}/{y}.jpeg"), or null
    this.orthoAbsent = false;            // the server answers ?absent=204 (metadata.json ortho_absent)
    this.coverage = null;                // metadata.json's bounds_mercator, or null
    this.sourceMaxZoom = Infinity;       // metadata.json's maxzoom
    this.inFlight = 0;
  }

  // tiles/metadata.json (server/tiles.py): the zoom range and the Mercator bounds of the source
  async tileMetadata() {
    const resp = await fetch("tiles/metadata.json", { cache: "no-store" });
    if (resp.status === 404) {
      throw new Error("this server serves no terrain tiles (GET tiles/metadata.json answered 404): " +
                      "start it with `cli.py serve --dem FILE` or `--tiles DIR`");
    }
    if (!resp.ok) throw new Error(`GET tiles/metadata.json answered ${resp.status}`);
    const meta = await resp.json();
    if (Number.isInteger(meta.maxzoom)) this.sourceMaxZoom = meta.maxzoom;
    if (Array.isArray(meta.bounds_mercator) && meta.bounds_mercator.length === 4) this.coverage = meta.bounds_mercator;
    // "/ortho/{z}/{x}/{y}.jpeg" -> relative to the page (as tiles/...), so a path prefix still works
    if (typeof meta.ortho === "string" && ["{z}", "{x}", "{y}"].every((k) => meta.ortho.includes(k))) {
      this.orthoPattern = meta.ortho.replace(/^\/+/, "");
      this.orthoAbsent = typeof meta.ortho_absent === "string" && meta.ortho_absent.includes("absent=204");
    }
    this.ortho.pattern = this.orthoPattern;
    return meta;
  }

  // a frame's selection not loaded yet ({key, z, x, y}): queued, then pump(); a tile waiting as a
  // neighbour moves to the tiles (one fetch serves both: fetchTile tells the aprons too)
  want(tiles) {
    for (const t of tiles) {
      if (this.pending.has(t.key)) continue;
      const neighbour = this.neighbourPending.get(t.key);
      if (neighbour && !neighbour.started) this.neighbourPending.delete(t.key);
      this.pending.set(t.key, { z: t.z, x: t.x, y: t.y });
    }
    this.pump();
  }

  // nothing waiting or in flight: heights, photos, neighbours, aprons
  idle() {
    return this.pending.size === 0 && this.orthoPending.size === 0 && this.neighbourPending.size === 0 &&
      this.aprons.waiting === 0;
  }

  // GET tiles/{z}/{x}/{y}.png -> its decodeHeights result, null where there is no tile (404 / 204),
  // or RETRY (503: the server's tile queue is full; the tile stays started until the timer lets
  // pump() ask again)
  async getHeights(tile) {
    const key = tileKey(tile);
    const resp = await fetch(`tiles/${key}.png`);
    if (resp.status === 404 || resp.status === 204) return null;
    if (resp.status === 503 && (tile.retries || 0) < 20) {
      tile.retries = (tile.retries || 0) + 1;
      setTimeout(() => { tile.started = false; this.pump(); }, 500 * tile.retries);
      return RETRY;
    }
    if (!resp.ok) throw new Error(`GET tiles/${key}.png answered ${resp.status}`);
    const bitmap = await createImageBitmap(await resp.blob(),
                                           { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    const rgba = this.renderer.readBitmap(bitmap);
    const decoded = decodeHeights(rgba, bitmap.width, bitmap.height);
    bitmap.close();
    return decoded;
  }

  async fetchTile(tile) {
    const key = tileKey(tile);
    let retry = false;
    try {
      const decoded = await this.getHeights(tile);
      if (decoded === RETRY) { retry = true; return; }
      if (decoded === null) {
        this.missing.add(key);
        this.aprons.known(tile, null);
        this.applyAprons();
        return;
      }
      this.renderer.addTile(key, decoded);
      this.loaded.add(key);
      for (const t of this.aprons.loaded(tile, decoded)) this.wantNeighbour(t);
      this.applyAprons();
      if (this.orthoPattern) this.orthoPending.set(key, { z: tile.z, x: tile.x, y: tile.y });
    } catch (err) {
      this.fail(err instanceof Error && err.message.startsWith("GET") ? err : new Error(`tile ${key}: ${err.message || err}`));
    } finally {
      if (!retry) this.pending.delete(key);
      this.inFlight--;
      this.pump();
      this.requestFrame();
    }
  }

  // -- the height apron (apron.js): each loaded tile's same-zoom neighbours, heights only --------
  wantNeighbour(t) {
    const key = tileKey(t);
    if (this.pending.has(key) || this.neighbourPending.has(key) || this.loaded.has(key)) return;   // on its way, or known
    if (this.outside(t) || this.isMissing(t)) { this.aprons.known(t, null); return; }
    this.neighbourPending.set(key, { z: t.z, x: t.x, y: t.y });
  }

  async fetchNeighbour(tile) {
    const key = tileKey(tile);
    let retry = false;
    try {
      const decoded = await this.getHeights(tile);
      if (decoded === RETRY) { retry = true; return; }
      if (decoded === null) this.missing.add(key);
      this.aprons.known(tile, decoded && decoded.raw);
    } catch (err) {           // that side of the apron is extrapolated, as for a missing neighbour
      console.warn(`view: neighbour heights ${key}: ${err.message || err} (the edge is extrapolated)`);
      this.aprons.known(tile, null);
    } finally {
      if (!retry) {
        this.neighbourPending.delete(key);
        this.applyAprons();
      }
      this.inFlight--;
      this.pump();
      this.requestFrame();
    }
  }

  applyAprons() {
    for (const { key, texels, flags } of this.aprons.take()) this.renderer.setApron(key, texels, flags);
  }

  // the tile's ortho photo (same TMS ids): decoded and uploaded as its albedo; 404 = none
  async fetchOrtho(tile) {
    // ?absent=204: no photo is a 204, not a 404 the browser would log as a failed resource load
    const key = tileKey(tile);
    const url = this.orthoPattern.replace("{z}", tile.z).replace("{x}", tile.x).replace("{y}", tile.y)
      + (this.orthoAbsent ? "?absent=204" : "");
    let retry = false;
    try {
      const resp = await fetch(url);
      if (resp.status === 404 || resp.status === 204) {
        this.ortho.missing++;
        return;
      }
      if (resp.status === 503 && (tile.retries || 0) < 20) {    // the server's tile queue is full
        tile.retries = (tile.retries || 0) + 1;
        retry = true;
        setTimeout(() => { tile.started = false; this.pump(); }, 500 * tile.retries);
        return;
      }
      if (!resp.ok) throw new Error(`GET ${url} answered ${resp.status}`);
      const bitmap = await createImageBitmap(await resp.blob(),
                                             { colorSpaceConversion: "none", premultiplyAlpha: "none" });
      if (this.renderer.setOrtho(key, bitmap)) this.ortho.loaded++;
      bitmap.close();
    } catch (err) {           // the heights are still drawn: the tint stays, the page goes on
      this.ortho.failed++;
      console.warn(`view: ortho photo ${key}: ${err.message || err} (the hypsometric tint stays)`);
    } finally {
      if (!retry) this.orthoPending.delete(key);
      this.inFlight--;
      this.pump();
      this.requestFrame();
    }
  }

  pump() {           // height tiles first, their neighbours, then photos; at most MAX_FETCHES in flight
    const queues = [[this.pending, (t) => this.fetchTile(t)], [this.neighbourPending, (t) => this.fetchNeighbour(t)],
                    [this.orthoPending, (t) => this.fetchOrtho(t)]];
    for (const [queue, start] of queues) {
      for (const [, tile] of queue) {
        if (this.inFlight >= MAX_FETCHES) return;
        if (tile.started) continue;
        tile.started = true;
        this.inFlight++;
        start(tile);
      }
    }
  }

  isMissing(tile) {   // the tile or an ancestor answered 404
    for (let t = tile; ; t = { z: t.z - 1, x: t.x >> 1, y: t.y >> 1 }) {
      if (this.missing.has(tileKey(t))) return true;
      if (t.z === 0) return false;
    }
  }

  outside(tile) {   // beyond the source's bounds (tiles/metadata.json): no data to ask for
    const coverage = this.coverage;
    if (!coverage) return false;
    const [x0, y0, x1, y1] = tileBounds(tile);
    return !(x0 < coverage[2] && coverage[0] < x1 && y0 < coverage[3] && coverage[1] < y1);
  }

  canRefine(tile) {
    return this.loaded.has(tileKey(tile)) && !children(tile).every((t) => this.isMissing(t) || this.outside(t));
  }
}
