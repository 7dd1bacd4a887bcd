// main.js: the /view page: manifest -> programs (es300, default variants) -> camera from the URL
// -> tiles (selection, GET tiles/{z}/{x}/{y}.png) -> frames; orbit and zoom with the mouse.
//
// document.body.dataset: state = loading | ready (after the first frame with every selected tile
// drawn) | error (with #message shown); revision = the manifest's; tiles = tiles in that frame.
// window.shaderkitView: { glError (gl.getError() after the last frame), frames, tiles, camera }.

import { Camera, add, encodePoint, length, scale, sub, viewFromQuery, worldToLatLonAlt } from "./camera.js";
import { Renderer } from "./render.js";
import { children, decodeHeights, selectTiles, tileBounds, tileKey } from "./tiles.js";

const TARGET = "es300";
const PROGRAMS = ["atmosphere_bg", "tile", "compose"];
const MAX_FETCHES = 6;

const body = document.body;
const canvas = document.getElementById("view");
const message = document.getElementById("message");
const query = new URLSearchParams(location.search);
const client = (query.get("client") || "view-" + Math.random().toString(16).slice(2, 10))
  .replace(/[^\w.:@+\- ]/g, "_").slice(0, 64);
const exposed = window.shaderkitView = {
  glError: null, frames: 0, tiles: 0, camera: null, missing: 0,
  readSky: () => renderer.readSky(), terrainShare: () => renderer.terrainShare(),
};

let renderer = null, view = null, failed = false;
const texts = new Map();              // blob hash -> text
const loaded = new Set();             // tile keys with textures
const missing = new Set();            // tile keys answered 404 / 204
const pending = new Map();            // tile key -> tile, waiting or in flight
let inFlight = 0, frameQueued = false, readyOnce = false;
let revision = 0, epoch = null;
const programHashes = {};

function fail(err) {
  failed = true;
  body.dataset.state = "error";
  message.textContent = String(err && err.message ? err.message : err);
  message.hidden = false;
  console.warn("view:", message.textContent);   // a warning: the page shows it, tests read the state
}

function numberParam(name, fallback, lo, hi) {
  const raw = query.get(name);
  if (raw === null) return fallback;
  const value = Number(raw);
  if (!Number.isFinite(value) || value < lo || value > hi) throw new Error(`URL ${name}: want ${lo}..${hi}, got ${raw}`);
  return value;
}

// -- programs -----------------------------------------------------------------------------------
function defaultVariant(entry) {
  const defaults = Object.fromEntries(Object.entries(entry.axes || {}).map(([a, spec]) => [a, String(spec.default)]));
  const keys = Object.keys(entry.variants);
  const isDefault = (key) => key.split(",").filter(Boolean).every((pair) => {
    const [axis, value] = pair.split("=");
    return !(axis in defaults) || defaults[axis] === value;
  });
  return keys.find(isDefault) || keys[0];
}

async function blob(hash) {
  if (!texts.has(hash)) {
    const resp = await fetch("blob/" + hash);
    if (!resp.ok) throw new Error(`GET blob/${hash} answered ${resp.status}`);
    texts.set(hash, await resp.text());
  }
  return texts.get(hash);
}

async function report(name, variant, result) {
  const doc = { client, revision, program: name, variant, target: TARGET };
  if (Object.keys(result.logs).length || !result.link) doc.logs = result.logs;
  else doc.log = result.link;
  try {
    const resp = await fetch("diagnostics", { method: "POST", headers: { "Content-Type": "application/json" },
                                              body: JSON.stringify(doc) });
    return resp.ok ? (await resp.json()).diagnostics || [] : [];
  } catch (err) {
    return [];
  }
}

async function syncPrograms() {
  const resp = await fetch("manifest.json", { cache: "no-store" });
  if (!resp.ok) throw new Error(`GET manifest.json answered ${resp.status}`);
  const doc = await resp.json();
  if (doc.revision === revision && doc.epoch === epoch) return false;
  const errors = [];
  for (const name of PROGRAMS) {
    const entry = doc.programs && doc.programs[name];
    if (!entry) throw new Error(`the manifest has no program ${name}`);
    const variant = defaultVariant(entry);
    const target = entry.variants[variant][TARGET];
    if (!target) throw new Error(`program ${name} (${variant}) has no ${TARGET} target`);
    if (programHashes[name] === target.program && doc.epoch === epoch) continue;
    const sources = {};
    for (const [stage, hash] of Object.entries(target.stages)) sources[stage] = await blob(hash);
    revision = doc.revision;
    const result = renderer.setProgram(name, sources);
    const mapped = await report(name, variant, result);
    if (!result.ok) {
      const where = mapped.filter((d) => d.severity === "error")
        .map((d) => `${d.location || "?"}: ${d.message}`).join("\n");
      errors.push(`${name} (${variant}) failed to ${result.link ? "link" : "compile"}:\n` +
                  (where || result.link || Object.values(result.logs).join("\n")));
    } else {
      programHashes[name] = target.program;
    }
  }
  revision = doc.revision;
  epoch = doc.epoch;
  body.dataset.revision = String(revision);
  if (errors.length && !PROGRAMS.every((n) => renderer.programs[n])) throw new Error(errors.join("\n"));
  if (errors.length) fail(errors.join("\n"));   // an older good program stays drawn
  else if (failed) { failed = false; message.hidden = true; body.dataset.state = readyOnce ? "ready" : "loading"; }
  return true;
}

// -- tiles --------------------------------------------------------------------------------------
async function fetchTile(tile) {
  const key = tileKey(tile);
  let retry = false;
  try {
    const resp = await fetch(`tiles/${key}.png`);
    if (resp.status === 404 || resp.status === 204) {
      missing.add(key);
      return;
    }
    if (resp.status === 503 && (tile.retries || 0) < 20) {    // the server's tile queue is full
      tile.retries = (tile.retries || 0) + 1;
      retry = true;           // stays pending (started) until the timer lets pump() ask again
      setTimeout(() => { tile.started = false; pump(); }, 500 * tile.retries);
      return;
    }
    if (!resp.ok) throw new Error(`GET tiles/${key}.png answered ${resp.status}`);
    const bitmap = await createImageBitmap(await resp.blob(),
                                           { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    const rgba = renderer.readBitmap(bitmap);
    const decoded = decodeHeights(rgba, bitmap.width, bitmap.height);
    bitmap.close();
    renderer.addTile(key, decoded);
    loaded.add(key);
  } catch (err) {
    fail(err instanceof Error && err.message.startsWith("GET") ? err : new Error(`tile ${key}: ${err.message || err}`));
  } finally {
    if (!retry) pending.delete(key);
    inFlight--;
    pump();
    requestFrame();
  }
}

function pump() {
  for (const [key, tile] of pending) {
    if (inFlight >= MAX_FETCHES) break;
    if (tile.started) continue;
    tile.started = true;
    inFlight++;
    fetchTile(tile);
  }
}

function isMissing(tile) {   // the tile or an ancestor answered 404
  for (let t = tile; ; t = { z: t.z - 1, x: t.x >> 1, y: t.y >> 1 }) {
    if (missing.has(tileKey(t))) return true;
    if (t.z === 0) return false;
  }
}

function outside(tile) {   // beyond the source's bounds (tiles/metadata.json): no data to ask for
  if (!coverage) return false;
  const [x0, y0, x1, y1] = tileBounds(tile);
  return !(x0 < coverage[2] && coverage[0] < x1 && y0 < coverage[3] && coverage[1] < y1);
}

function canRefine(tile) {
  return loaded.has(tileKey(tile)) && !children(tile).every((t) => isMissing(t) || outside(t));
}

// -- camera and frames --------------------------------------------------------------------------
function camera() {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  return new Camera(view.position, view.target, [w, h]);
}

function requestFrame() {
  if (frameQueued) return;
  frameQueued = true;
  requestAnimationFrame(frame);
}

function frame() {
  frameQueued = false;
  if (!renderer || !PROGRAMS.every((n) => renderer.programs[n])) return;
  try {
    const cam = camera();
    const selected = selectTiles(cam, { quality, maxZoom, maxTiles: 512, canRefine })
      .filter((t) => !outside(t)).map((t) => ({ ...t, key: tileKey(t) }));
    const wanted = selected.filter((t) => !loaded.has(t.key) && !isMissing(t));
    for (const t of wanted) if (!pending.has(t.key)) pending.set(t.key, { z: t.z, x: t.x, y: t.y });
    pump();
    const drawable = selected.filter((t) => loaded.has(t.key));
    const drawn = renderer.draw(cam, drawable);
    const error = renderer.gl.getError();
    exposed.glError = error;
    exposed.frames++;
    exposed.tiles = drawn;
    exposed.missing = selected.length - drawable.length - wanted.length;
    exposed.camera = { campos: encodePoint(worldToLatLonAlt(cam.position)),
                       lookat: encodePoint(worldToLatLonAlt(cam.target)) };
    body.dataset.tiles = String(drawn);
    if (error !== renderer.gl.NO_ERROR) throw new Error(`WebGL error 0x${error.toString(16)} after the frame`);
    // ready: nothing left to fetch, so every selected tile that exists was drawn (and the next
    // selection, with what this one loaded, refines nothing further)
    if (wanted.length === 0 && pending.size === 0 && !failed) {
      const again = selectTiles(cam, { quality, maxZoom, maxTiles: 512, canRefine }).filter((t) => !outside(t));
      if (again.length === selected.length && again.every((t, i) => tileKey(t) === selected[i].key)) {
        readyOnce = true;
        body.dataset.state = "ready";
      } else {
        requestFrame();
      }
    } else if (!failed && !readyOnce) {
      body.dataset.state = "loading";
    }
  } catch (err) {
    fail(err);
  }
}

// -- mouse: left drag orbits the look-at point, the wheel zooms towards it --------------------
function orbit(dx, dy) {
  const offset = sub(view.position, view.target);
  const dist = length(offset);
  const yaw = -dx * 0.005, pitchDelta = -dy * 0.005;
  const c = Math.cos(yaw), s = Math.sin(yaw);
  let o = [offset[0] * c - offset[1] * s, offset[0] * s + offset[1] * c, offset[2]];
  const horizontal = Math.hypot(o[0], o[1]);
  const pitch = Math.min(Math.max(Math.atan2(o[2], horizontal) + pitchDelta, -0.1), 1.55);
  const dir = horizontal > 0 ? [o[0] / horizontal, o[1] / horizontal] : [0, -1];
  o = [dir[0] * Math.cos(pitch) * dist, dir[1] * Math.cos(pitch) * dist, Math.sin(pitch) * dist];
  view.position = add(view.target, o);
  requestFrame();
}

function zoom(deltaY) {
  const offset = sub(view.position, view.target);
  const factor = Math.min(Math.max(Math.exp(deltaY * 0.001), 0.5), 2.0);
  const next = scale(offset, factor);
  if (length(next) > 10 && length(next) < 2e6) view.position = add(view.target, next);
  requestFrame();
}

let drag = null;
canvas.addEventListener("pointerdown", (e) => {
  if (e.button !== 0) return;
  drag = { x: e.clientX, y: e.clientY };
  canvas.setPointerCapture(e.pointerId);
});
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  orbit(e.clientX - drag.x, e.clientY - drag.y);
  drag = { x: e.clientX, y: e.clientY };
});
canvas.addEventListener("pointerup", () => { drag = null; });
canvas.addEventListener("wheel", (e) => { e.preventDefault(); zoom(e.deltaY); }, { passive: false });
window.addEventListener("resize", requestFrame);

// -- start --------------------------------------------------------------------------------------
let quality = 0.5, maxZoom = 18, coverage = null;

// tiles/metadata.json (server/tiles.py): the zoom range and the Mercator bounds of the source
async function tileMetadata() {
  const resp = await fetch("tiles/metadata.json", { cache: "no-store" });
  if (resp.status === 404) {
    throw new Error("this server serves no terrain tiles (GET tiles/metadata.json answered 404): " +
                    "start it with `cli.py serve --dem FILE` or `--tiles DIR`");
  }
  if (!resp.ok) throw new Error(`GET tiles/metadata.json answered ${resp.status}`);
  const meta = await resp.json();
  if (Number.isInteger(meta.maxzoom)) maxZoom = Math.min(maxZoom, meta.maxzoom);
  if (Array.isArray(meta.bounds_mercator) && meta.bounds_mercator.length === 4) coverage = meta.bounds_mercator;
  return meta;
}
async function start() {
  body.dataset.state = "loading";
  try {
    quality = numberParam("quality", 0.5, 1e-3, 16);
    maxZoom = numberParam("maxzoom", 18, 0, 30);
    view = viewFromQuery(query);
    renderer = new Renderer(canvas);
    await tileMetadata();
    canvas.addEventListener("webglcontextlost", (e) => { e.preventDefault(); fail(new Error("the WebGL context was lost")); });
    await syncPrograms();
    if (failed) return;
    requestFrame();
    const events = new EventSource("events?client=" + encodeURIComponent(client));
    events.addEventListener("revision", async () => {
      try { if (await syncPrograms()) requestFrame(); } catch (err) { fail(err); }
    });
  } catch (err) {
    fail(err);
  }
}

start();
