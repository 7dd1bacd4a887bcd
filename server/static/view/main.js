// main.js: the /view page: manifest -> programs (es300, the variants the URL's config picks) ->
// camera from the URL -> tiles (selection, GET tiles/{z}/{x}/{y}.png, and where metadata.json
// names an `ortho` pattern, the tile's photo GET ortho/{z}/{x}/{y}.jpeg as its albedo) -> frames; orbit and zoom
// with the mouse, O / Shift+O cycle the overlays (as the desktop viewer; the address bar's config
// follows).
//
// document.body.dataset: state = loading | ready (after the first frame with every selected tile
// drawn, and every loaded tile's ortho photo asked for: drawn, or 404 = none) | error (with #message shown: a fatal error, or the newest revision's shader / build
// errors while the last good programs stay drawn); revision = the manifest's; tiles = tiles drawn.
// window.shaderkitView: { glError (gl.getError() after the last frame), frames, tiles, camera,
//   driver, reports (POST /diagnostics answers), timings, events (SSE state), urlState,
//   axes (the axis values of the programs installed), frameAxes (those of the last frame drawn),
//   programs ({name: {hash, variant}} installed), setOverlay(mode),
//   ortho ({pattern (null: the server serves none), loaded, missing (404), failed}),
//   albedoKinds() ({tint, ortho}: the loaded tiles' albedo) }.
//
// Ortho photos: the albedo of a tile is its photo where the server has one (renderer/terrain/
// albedo.py), else the hypsometric tint of its heights (tiles.js). Once a height tile is loaded,
// its photo is asked for with the same TMS ids, with ?absent=204 where metadata.json's ortho_absent
// offers it (a 404 / 204: no photo, the tint stays; another
// failure: a console warning, the tint stays); height fetches go first, both share MAX_FETCHES.
//
// Variants: the config's overlay_mode, overlay_postshading_enabled, normal_mode,
// height_lines_enabled and curtain_settings[0] map to axes as `render --url` maps them
// (urlstate.js AXIS_FIELDS); each program's variant is looked up in the manifest (variants.js
// variantFor), compiled on first use and kept by program hash, so switching back costs nothing.
// A variant the manifest does not list falls back, axis by axis, to the default (a console note,
// the field listed in urlState.ignored); so do the passes the page does not draw (the shadow map
// thumbnails). SSAO and shadows: the config's ssao_enabled / ssao_kernel / csm_enabled and the
// fragment's #ssao=SET / #shadows=SET pick the named sets (effects.js; their passes in ssao.js,
// shadows.js, cascades.js).
// The fragment's #pipeline=forward (a page setting: the original's config has no such field)
// asks for the FORWARD_SHADING variants, drawn as render.js's forward frame where served and
// allowed (else deferred, "#pipeline" listed in urlState.ignored).
//
// Hot reload: /events (Server-Sent Events) -> manifest.json -> only the programs whose identity
// (the variant's `program` hash) changed are compiled; all of a revision's good programs are
// swapped in together, between two frames; a failed one keeps its last good program drawn and its
// mapped error (POST /diagnostics answers file:line:col and the source line) shown until a good
// revision. A server restart (new epoch) is found by reconnecting and re-reading the manifest.

import { Camera, add, encodePoint, length, scale, sub, viewFromQuery, worldToLatLonAlt } from "./camera.js";
import { Renderer, sharedConfig } from "./render.js";
import { children, decodeHeights, selectTiles, tileBounds, tileKey } from "./tiles.js";
import { AXIS_FIELDS, PASS_FIELDS, configFromBuffer, decodeConfig, decodeDate, encodeConfig, lightDirection,
  normalizeAxes, suncalcAngles } from "./urlstate.js";
import { MATRIX_FORMAT, defaultVariant, stageSource, variantFor } from "./variants.js";
import { ApronBook } from "./apron.js";
import { EFFECT_PROGRAMS, dropEffect, effectPrograms, frameEffects, manifestProgram } from "./effects.js";

const TARGET = "es300";
const PROGRAMS = ["atmosphere_bg", "tile", "compose"];
const MAX_FETCHES = 6;
const TIMED_FRAMES = 5;          // frames timed (draw + renderer.sync(): the GPU done) after each revision
const URL_THROTTLE_MS = 250;
const OVERLAY_ORDER = [0, 1, 2, 3, 4, 5, 100, 101, 102, 103];   // scene/settings.py OVERLAYS (O, Shift+O)
// the axes given up first when the manifest lacks a variant (the overlay last)
const FALLBACK_ORDER = ["FORWARD_SHADING", "CURTAIN_MODE", "HEIGHT_LINES", "NORMAL_MODE", "OVERLAY_POSTSHADING",
  "OVERLAY_MODE"];
// page settings that pick an axis (the fragment: #pipeline=forward, the report's comparison; not a
// field of the original's config): axis -> [setting, value -> axis value]
const PAGE_AXES = { FORWARD_SHADING: ["pipeline", (v) => ({ deferred: 0, forward: 1 })[v]] };
const forwardDrawn = (variant) => /(^|,)FORWARD_SHADING=1(,|$)/.test(variant || "");

const body = document.body;
const canvas = document.getElementById("view");
const message = document.getElementById("message");
// The address bar's query holds the original's keys only (renderer/scene/urlstate.py KEYS), so
// `cli.py url decode` and `render --url` read the page's URL; the page's own settings (client,
// maxzoom) live in the fragment: /view?campos=...&lookat=...#client=me&maxzoom=12 (read from the
// query too, for older links, and moved to the fragment when the page writes its URL).
const SCENE_KEYS = ["config", "campos", "lookat", "date", "quality"];
const query = sceneQuery(location.search);
const fragment = new URLSearchParams(location.hash.slice(1));
const pageParam = (name) => (fragment.has(name) ? fragment.get(name) : query.get(name));
const client = (pageParam("client") || "view-" + Math.random().toString(16).slice(2, 10))
  .replace(/[^\w.:@+\- ]/g, "_").slice(0, 64);
const exposed = window.shaderkitView = {
  glError: null, frames: 0, tiles: 0, camera: null, missing: 0, driver: null, reports: [], timings: [],
  events: "connecting", urlState: {}, settings: { client },
  viewPoints: () => view && { campos: worldToLatLonAlt(view.position), lookat: worldToLatLonAlt(view.target) },
  readSky: () => renderer.readSky(), terrainShare: () => renderer.terrainShare(),
  meanColour: () => renderer.meanColour(),
  ortho: { pattern: null, loaded: 0, missing: 0, failed: 0 },
  albedoKinds: () => renderer.albedoKinds(),
  // the height apron: tiles drawn with it / loaded without it yet, neighbour fetches waiting
  aprons: () => ({ made: [...renderer.tiles.values()].filter((t) => t.apron).length, waiting: aprons.waiting,
                   fetching: neighbourPending.size }),
  groundHeight: () => renderer.groundHeight,   // world z of the plane beyond the data, last frame
  effects: () => renderer.effects.summary(),   // the SSAO targets, heightmap, cascades that exist now
  axes: {}, programs: {},
  setOverlay: (mode) => setOverlay(mode),
  // benchmarks: n more draws of the last frame's camera and tiles, each draw + sync in ms
  timeFrames: (n) => {
    if (!lastFrame) return [];
    const out = [];
    for (let i = 0; i < n; i++) {
      const t0 = performance.now();
      renderer.draw(lastFrame.cam, lastFrame.drawable);
      renderer.sync();
      out.push(performance.now() - t0);
    }
    return out;
  },
  // benchmarks (bench pipeline --browser): n draws as timeFrames, each with its stages
  // ({stage: ms}, each ended by a 1-pixel read-back of its target: render.js mark) and total
  timeStages: (n) => {
    if (!lastFrame) return [];
    const out = [];
    renderer.sync();                   // a frame still drawing (requestFrame) is not the first stage's
    for (let i = 0; i < n; i++) {
      renderer.profile = {};
      const t0 = performance.now();
      renderer.draw(lastFrame.cam, lastFrame.drawable);
      renderer.sync();
      out.push({ total: performance.now() - t0, stages: renderer.profile });
    }
    renderer.profile = null;
    return out;
  },
  // the pipeline drawn from now on ("forward" | "deferred"), as #pipeline= does; resolves to
  // the one drawn (a view the forward variants cannot draw stays deferred, as render's does)
  setPipeline: (mode) => setPageAxis("FORWARD_SHADING", mode),
  // the AO / shadow sets drawn from now on (names or null), as #ssao= / #shadows= do; resolves to
  // the sets wanted ({ssao, shadows}; a URL config still wins, as at load)
  setEffects: (ssao, shadows) => setEffects(ssao, shadows),
  setPhong: async (on) => {            // config's phong_enabled (flat: the report's "no shading")
    uboBase = { ...uboBase, phong_enabled: on ? 1 : 0 };
    await schedule(true);
    requestFrame();
    return uboBase.phong_enabled;
  },
};

let renderer = null, view = null, fatal = false, lastFrame = null;
const texts = new Map();              // blob hash -> text
const loaded = new Set();             // tile keys with textures
const missing = new Set();            // tile keys answered 404 / 204
const pending = new Map();            // tile key -> tile, waiting or in flight
const orthoPending = new Map();       // tile key -> tile whose photo is waiting or in flight
const neighbourPending = new Map();   // tile key -> a loaded tile's neighbour whose heights are asked for
const aprons = new ApronBook();       // the loaded tiles' neighbours' heights (apron.js)
let orthoPattern = null;              // metadata.json's ortho pattern, relative ("ortho/{z}/{x}/{y}.jpeg"), or null
let orthoAbsent = false;              // the server answers ?absent=204 (metadata.json ortho_absent)
let inFlight = 0, frameQueued = false, readyOnce = false;
let revision = 0, epoch = null;
const installed = {};                 // program name -> {hash, variant, logs, link, revision} drawn now
const linked = new Map();             // program hash -> {program, logs}: every good program compiled
let lastDoc = null;                   // the newest manifest read
let wanted = {};                      // axis -> value the URL / the O key asks for
let urlConfig = null;                 // the URL's config fields (doubles as given), or null
let configText = null;                // the config the page wrote (after O), else the URL's stays
let uboBase = {};                     // shared_config overrides but the variant fields (config, date)
let effects = frameEffects(null);     // the AO / shadow sets wanted (effects.js)
let shaderErrors = "", buildErrors = "";
let timing = null;                    // {revision, samples: [ms]} while frames are timed

function fail(err) {                  // fatal: the page stops drawing
  fatal = true;
  body.dataset.state = "error";
  message.textContent = String(err && err.message ? err.message : err);
  message.hidden = false;
  console.warn("view:", message.textContent);   // a warning: the page shows it, tests read the state
}

const blocked = () => fatal || !!shaderErrors || !!buildErrors;

function showErrors() {               // the overlay for shader / build errors (not fatal ones)
  if (fatal) return;
  const text = [buildErrors, shaderErrors].filter(Boolean).join("\n\n");
  if (text) {
    body.dataset.state = "error";
    message.textContent = text;
    message.hidden = false;
  } else {
    message.hidden = true;
    body.dataset.state = readyOnce ? "ready" : "loading";
    requestFrame();
  }
}

// a mapped diagnostic as a compiler prints it (server/build.py render_diagnostic)
function describe(d) {
  const out = [`${d.location || (d.injected ? "<" + d.injected + ">" : "?")}: ${d.severity}: ${d.message}`];
  if (d.source_text !== null && d.source_text !== undefined) {
    out.push("    " + d.source_text);
    if (d.column) out.push("    " + d.source_text.slice(0, d.column - 1).replace(/[^\t]/g, " ") + "^");
  }
  for (const inc of d.included_from || []) out.push(`    included from ${inc.path}:${inc.line}`);
  return out.join("\n");
}

// the query's parts as urlstate.py reads them: split on '&' and the first '=', percent-decoded
// ('+' stays '+', unlike URLSearchParams); raw keeps each part's text as it is
function splitQuery(search) {
  const decode = (text) => { try { return decodeURIComponent(text); } catch (err) { return text; } };
  return search.replace(/^\?/, "").split("&").filter(Boolean).map((raw) => {
    const i = raw.indexOf("=");
    return { raw, key: decode(i < 0 ? raw : raw.slice(0, i)), value: i < 0 ? null : decode(raw.slice(i + 1)) };
  });
}
function sceneQuery(search) {       // {get(key) -> the first value or null}
  const found = new Map();
  for (const { key, value } of splitQuery(search)) if (value !== null && !found.has(key)) found.set(key, value);
  return { get: (key) => (found.has(key) ? found.get(key) : null) };
}

function numberParam(name, fallback, lo, hi) {
  const raw = SCENE_KEYS.includes(name) ? query.get(name) : pageParam(name);
  if (raw === null) return fallback;
  const value = Number(raw);
  if (!Number.isFinite(value) || value < lo || value > hi) throw new Error(`URL ${name}: want ${lo}..${hi}, got ${raw}`);
  return value;
}

// -- programs -----------------------------------------------------------------------------------
async function blob(hash) {
  if (!texts.has(hash)) {
    const resp = await fetch("blob/" + hash);
    if (!resp.ok) throw new Error(`GET blob/${hash} answered ${resp.status}`);
    texts.set(hash, await resp.text());
  }
  return texts.get(hash);
}

// POST /diagnostics (same origin): one program's logs; answers the mapped diagnostics or null
async function post({ kind = "compile", ...doc }) {
  const driver = exposed.driver || {};
  const full = { client, target: TARGET, vendor: driver.vendor, renderer: driver.renderer, ...doc };
  try {
    const resp = await fetch("diagnostics", { method: "POST", headers: { "Content-Type": "application/json" },
                                              body: JSON.stringify(full), credentials: "same-origin" });
    const answer = resp.ok ? await resp.json() : null;
    exposed.reports.push({ program: doc.program, revision: doc.revision, kind,
                           status: resp.status });
    return answer ? answer.diagnostics || [] : null;
  } catch (err) {
    exposed.reports.push({ program: doc.program, revision: doc.revision, kind, status: 0 });
    return null;
  }
}

function logFields(logs, link, extra = "") {   // {logs} per stage, or one program-level {log}
  if (Object.keys(logs).length) {
    if (!extra) return { logs };
    const stage = "fragment" in logs ? "fragment" : Object.keys(logs)[0];
    return { logs: { ...logs, [stage]: logs[stage].replace(/\n?$/, "\n") + extra } };
  }
  return { log: [link, extra].filter(Boolean).join("\n") };
}

async function reportCompile(name, variant, result, rev) {
  return post({ revision: rev, program: manifestProgram(name), variant, ...logFields(result.logs, result.link) });
}

let syncing = false, syncAgain = false, syncFetch = false;
// one sync at a time; a revision (or an overlay key) during one runs another. reuse: the variants
// changed, not the revision: the last manifest read is used again
async function schedule(reuse = false) {
  syncFetch = syncFetch || reuse !== true;
  if (syncing) { syncAgain = true; return; }
  syncing = true;
  try {
    do {
      syncAgain = false;
      const fetchIt = syncFetch;
      syncFetch = false;
      if (await syncPrograms(!fetchIt)) requestFrame();
    } while (syncAgain);
  } catch (err) {
    if (!PROGRAMS.every((n) => renderer.programs[n])) fail(err);
    else console.warn("view: reload:", err.message || err);   // e.g. the server is restarting
  } finally {
    syncing = false;
  }
}

// the frame's variants in doc for the wanted axis values: {values (the axes drawn, one value per
// axis), rows: {program: variants.js row}, dropped: [axis the manifest has no variant for]}
function resolveFrame(doc, want) {
  const values = { ...want }, dropped = [];
  for (;;) {
    const norm = normalizeAxes(values), rows = {};
    let lacking = null;
    const slots = [...PROGRAMS.map((name) => ({ name, program: name, axes: {} })), ...effectPrograms(norm)];
    for (const { name, program, axes: pass } of slots) {
      const entry = doc.programs && doc.programs[program];
      if (!entry) throw new Error(`the manifest has no program ${program}`);
      rows[name] = variantFor(doc, entry, TARGET, { ...norm, ...pass });
      if (!rows[name]) { lacking = program; break; }
    }
    if (!lacking) return { values, rows, dropped };
    const effect = dropEffect(values, lacking, doc.programs[lacking].axes || {}, effects);   // a pass first
    if (effect) { dropped.push(effect); continue; }
    const axes = doc.programs[lacking].axes || {};
    const axis = FALLBACK_ORDER.find((a) => a in axes && a in values && values[a] !== axes[a].default);
    if (axis === undefined) {         // not even its default listed: the first one (defaultVariant)
      for (const name of PROGRAMS) {
        rows[name] = rows[name] || variantFor(doc, doc.programs[name], TARGET, norm)
          || defaultVariant(doc, doc.programs[name], TARGET);
        if (!rows[name]) throw new Error(`program ${name} has no ${TARGET} variant`);
      }
      return { values, rows, dropped };
    }
    values[axis] = axes[axis].default;
    dropped.push(axis);
  }
}

function servedPrograms(doc) {        // every program hash doc lists for the page's programs
  const out = new Set();
  for (const name of [...PROGRAMS, ...EFFECT_PROGRAMS]) {
    const entry = doc.programs && doc.programs[name];
    if (!entry) continue;
    if (doc.format === MATRIX_FORMAT) {
      const at = entry.targets && entry.targets[TARGET];
      for (const hash of (at && at.programs) || []) out.add(hash);
    } else {
      for (const per of Object.values(entry.variants || {})) if (per[TARGET]) out.add(per[TARGET].program);
    }
  }
  return out;
}

// a program from `linked` becomes `name` (render.js install() deletes the one it replaces: the
// cache owns them, so it is told of none; programs no manifest lists any more are deleted here)
function use(name, program) {
  renderer.programs[name] = null;
  renderer.install(name, program);
}

async function syncPrograms(reuse = false) {
  let doc = reuse ? lastDoc : null;
  if (!doc) {
    const resp = await fetch("manifest.json", { cache: "no-store" });
    if (!resp.ok) throw new Error(`GET manifest.json answered ${resp.status}`);
    doc = await resp.json();
    buildErrors = buildErrorText(doc.errors);
  }
  const frameSel = resolveFrame(doc, wanted);     // either manifest format (variants.js)
  const sameRevision = doc.revision === revision && doc.epoch === epoch;
  const names = Object.keys(frameSel.rows);      // PROGRAMS and the effects' passes (effects.js)
  if (sameRevision && names.every((n) => installed[n] && installed[n].hash === frameSel.rows[n].program)) {
    noteVariants(frameSel);
    showErrors();
    return false;
  }
  lastDoc = doc;
  const newEpoch = doc.epoch !== epoch;
  const compiled = [];
  for (const name of names) {
    const target = frameSel.rows[name];
    const variant = target.variant;
    if (installed[name] && installed[name].hash === target.program) continue;   // same identity: kept
    const have = linked.get(target.program);
    if (have) {                                   // compiled before (another overlay, an older revision)
      compiled.push({ name, variant, hash: target.program, cached: true,
                      result: { ok: true, program: have.program, logs: have.logs, link: "" } });
      continue;
    }
    const sources = {};
    for (const [stage, hash] of Object.entries(target.stages)) {
      sources[stage] = stageSource(doc, hash, await blob(hash), target.values);
    }
    const result = renderer.compileProgram(sources);
    if (result.ok) linked.set(target.program, { program: result.program, logs: result.logs });
    compiled.push({ name, variant, hash: target.program, result });
  }
  // the swap: every good program of this revision at once (no frame runs inside this task)
  for (const c of compiled) {
    if (!c.result.ok) continue;
    use(c.name, c.result.program);
    installed[c.name] = { hash: c.hash, variant: c.variant, logs: c.result.logs, link: "", revision: doc.revision };
  }
  renderer.forward = forwardDrawn(installed.tile && installed.tile.variant);   // the frame its programs draw
  const served = servedPrograms(doc), drawn = new Set(Object.values(installed).map((i) => i.hash));
  for (const [hash, { program }] of linked) {
    if (!served.has(hash) && !drawn.has(hash)) { renderer.gl.deleteProgram(program); linked.delete(hash); }
  }
  exposed.programs = Object.fromEntries(Object.entries(installed).map(([n, i]) => [n, { hash: i.hash, variant: i.variant }]));
  noteVariants(frameSel);
  const revisionChanged = !sameRevision;
  revision = doc.revision;
  epoch = doc.epoch;
  body.dataset.epoch = epoch;
  body.dataset.revision = String(revision);
  // driver reports: every recompiled program; after a server restart the kept ones again
  const reports = compiled.map((c) => (c.cached ? Promise.resolve(null) : reportCompile(c.name, c.variant, c.result, revision)));
  if (newEpoch) {
    for (const name of PROGRAMS) {
      if (installed[name] && !compiled.some((c) => c.name === name)) {
        reports.push(reportCompile(name, installed[name].variant, { logs: installed[name].logs, link: "" }, revision));
      }
    }
  }
  const answers = await Promise.all(reports);
  const errors = [];
  compiled.forEach((c, i) => {
    if (c.result.ok) return;
    const mapped = (answers[i] || []).filter((d) => d.severity === "error");
    errors.push(`${c.name} (${c.variant || "default"}) failed to ${c.result.link ? "link" : "compile"} ` +
                `at revision ${revision}${installed[c.name] ? " (the last good one is drawn)" : ""}:\n` +
                (mapped.length ? mapped.map(describe).join("\n")
                  : c.result.link || Object.values(c.result.logs).join("\n")));
  });
  if (errors.length && !PROGRAMS.every((n) => renderer.programs[n])) throw new Error(errors.join("\n"));
  shaderErrors = errors.join("\n\n");   // a still broken program is compiled again: its error stays
  showErrors();
  if (revisionChanged) timing = { revision, samples: [] };   // a few timed frames, then the frame report
  return true;
}

function buildErrorText(errors) {
  if (!Array.isArray(errors) || !errors.length) return "";
  return "the server's build failed (the last good revision stays served):\n" + errors.map(describe).join("\n");
}

// the frame report: the compose program's logs with the frame timings as a note line
function reportTimings(t) {
  const c = installed.compose;
  if (!c) return;
  const ms = t.samples.slice().sort((a, b) => a - b);
  const median = ms[ms.length >> 1];
  const note = `view frame timings at revision ${t.revision}: ${ms.length} frames, draw + gl.finish + 1-pixel readPixels ` +
    `${t.samples.map((v) => v.toFixed(1)).join(" ")} ms (median ${median.toFixed(1)} ms), ` +
    `${canvas.width}x${canvas.height} px, ${exposed.tiles} tiles`;
  exposed.timings.push({ revision: t.revision, samples: t.samples, median });
  if (t.revision !== revision) return;          // a newer revision times its own frames
  post({ revision: t.revision, program: "compose", variant: c.variant, kind: "frames",
         ...logFields(c.logs, c.link, note) });
}

// -- tiles --------------------------------------------------------------------------------------
const RETRY = "retry";
// GET tiles/{z}/{x}/{y}.png -> its decodeHeights result, null where there is no tile (404 / 204),
// or RETRY (503: the server's tile queue is full; the tile stays started until the timer lets
// pump() ask again)
async function getHeights(tile) {
  const key = tileKey(tile);
  const resp = await fetch(`tiles/${key}.png`);
  if (resp.status === 404 || resp.status === 204) return null;
  if (resp.status === 503 && (tile.retries || 0) < 20) {
    tile.retries = (tile.retries || 0) + 1;
    setTimeout(() => { tile.started = false; pump(); }, 500 * tile.retries);
    return RETRY;
  }
  if (!resp.ok) throw new Error(`GET tiles/${key}.png answered ${resp.status}`);
  const bitmap = await createImageBitmap(await resp.blob(),
                                         { colorSpaceConversion: "none", premultiplyAlpha: "none" });
  const rgba = renderer.readBitmap(bitmap);
  const decoded = decodeHeights(rgba, bitmap.width, bitmap.height);
  bitmap.close();
  return decoded;
}

async function fetchTile(tile) {
  const key = tileKey(tile);
  let retry = false;
  try {
    const decoded = await getHeights(tile);
    if (decoded === RETRY) { retry = true; return; }
    if (decoded === null) {
      missing.add(key);
      aprons.known(tile, null);
      applyAprons();
      return;
    }
    renderer.addTile(key, decoded);
    loaded.add(key);
    for (const t of aprons.loaded(tile, decoded)) wantNeighbour(t);
    applyAprons();
    if (orthoPattern) orthoPending.set(key, { z: tile.z, x: tile.x, y: tile.y });
  } catch (err) {
    fail(err instanceof Error && err.message.startsWith("GET") ? err : new Error(`tile ${key}: ${err.message || err}`));
  } finally {
    if (!retry) pending.delete(key);
    inFlight--;
    pump();
    requestFrame();
  }
}

// -- the height apron (apron.js): each loaded tile's same-zoom neighbours, heights only ----------
function wantNeighbour(t) {
  const key = tileKey(t);
  if (pending.has(key) || neighbourPending.has(key) || loaded.has(key)) return;   // on its way, or known
  if (outside(t) || isMissing(t)) { aprons.known(t, null); return; }
  neighbourPending.set(key, { z: t.z, x: t.x, y: t.y });
}

async function fetchNeighbour(tile) {
  const key = tileKey(tile);
  let retry = false;
  try {
    const decoded = await getHeights(tile);
    if (decoded === RETRY) { retry = true; return; }
    if (decoded === null) missing.add(key);
    aprons.known(tile, decoded && decoded.raw);
  } catch (err) {           // that side of the apron is extrapolated, as for a missing neighbour
    console.warn(`view: neighbour heights ${key}: ${err.message || err} (the edge is extrapolated)`);
    aprons.known(tile, null);
  } finally {
    if (!retry) {
      neighbourPending.delete(key);
      applyAprons();
    }
    inFlight--;
    pump();
    requestFrame();
  }
}

function applyAprons() {
  for (const { key, texels, flags } of aprons.take()) renderer.setApron(key, texels, flags);
}

// the tile's ortho photo (same TMS ids): decoded and uploaded as its albedo; 404 = none
async function fetchOrtho(tile) {
  // ?absent=204: no photo is a 204, not a 404 the browser would log as a failed resource load
  const key = tileKey(tile), url = orthoPattern.replace("{z}", tile.z).replace("{x}", tile.x).replace("{y}", tile.y)
    + (orthoAbsent ? "?absent=204" : "");
  let retry = false;
  try {
    const resp = await fetch(url);
    if (resp.status === 404 || resp.status === 204) {
      exposed.ortho.missing++;
      return;
    }
    if (resp.status === 503 && (tile.retries || 0) < 20) {    // the server's tile queue is full
      tile.retries = (tile.retries || 0) + 1;
      retry = true;
      setTimeout(() => { tile.started = false; pump(); }, 500 * tile.retries);
      return;
    }
    if (!resp.ok) throw new Error(`GET ${url} answered ${resp.status}`);
    const bitmap = await createImageBitmap(await resp.blob(),
                                           { colorSpaceConversion: "none", premultiplyAlpha: "none" });
    if (renderer.setOrtho(key, bitmap)) exposed.ortho.loaded++;
    bitmap.close();
  } catch (err) {           // the heights are still drawn: the tint stays, the page goes on
    exposed.ortho.failed++;
    console.warn(`view: ortho photo ${key}: ${err.message || err} (the hypsometric tint stays)`);
  } finally {
    if (!retry) orthoPending.delete(key);
    inFlight--;
    pump();
    requestFrame();
  }
}

function pump() {           // height tiles first, their neighbours, then photos; at most MAX_FETCHES in flight
  for (const [queue, start] of [[pending, fetchTile], [neighbourPending, fetchNeighbour], [orthoPending, fetchOrtho]]) {
    for (const [, tile] of queue) {
      if (inFlight >= MAX_FETCHES) return;
      if (tile.started) continue;
      tile.started = true;
      inFlight++;
      start(tile);
    }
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
    lastFrame = { cam, drawable };
    const t0 = performance.now();
    const drawn = renderer.draw(cam, drawable);
    if (timing) {                                  // the few frames after a revision: timed
      renderer.sync();
      timing.samples.push(performance.now() - t0);
      if (timing.samples.length >= TIMED_FRAMES) { reportTimings(timing); timing = null; } else requestFrame();
    }
    const error = renderer.gl.getError();
    exposed.glError = error;
    exposed.frames++;
    exposed.frameAxes = exposed.axes;           // the axis values of the programs this frame drew
    exposed.tiles = drawn;
    exposed.missing = selected.length - drawable.length - wanted.length;
    exposed.camera = { campos: encodePoint(worldToLatLonAlt(cam.position)),
                       lookat: encodePoint(worldToLatLonAlt(cam.target)) };
    body.dataset.tiles = String(drawn);
    if (error !== renderer.gl.NO_ERROR) throw new Error(`WebGL error 0x${error.toString(16)} after the frame`);
    // ready: nothing left to fetch, so every selected tile that exists was drawn (and the next
    // selection, with what this one loaded, refines nothing further)
    if (wanted.length === 0 && pending.size === 0 && orthoPending.size === 0 && neighbourPending.size === 0 &&
        aprons.waiting === 0 && !fatal) {
      const again = selectTiles(cam, { quality, maxZoom, maxTiles: 512, canRefine }).filter((t) => !outside(t));
      if (again.length === selected.length && again.every((t, i) => tileKey(t) === selected[i].key)) {
        readyOnce = true;
        if (!blocked()) body.dataset.state = "ready";
      } else {
        requestFrame();
      }
    } else if (!blocked() && !readyOnce) {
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
  scheduleUrl();
}

function zoom(deltaY) {
  const offset = sub(view.position, view.target);
  const factor = Math.min(Math.max(Math.exp(deltaY * 0.001), 0.5), 2.0);
  const next = scale(offset, factor);
  if (length(next) > 10 && length(next) < 2e6) view.position = add(view.target, next);
  requestFrame();
  scheduleUrl();
}

// -- the address bar: campos / lookat / quality as the view changes (history.replaceState) ------
// The query keeps the original's keys in their order (config, date as given); any other part
// (client, maxzoom, a typo) moves to the fragment, where the decoder does not look.
function addressBar(camera) {
  const scene = new Map(), hash = new URLSearchParams(location.hash.slice(1));
  for (const { raw, key, value } of splitQuery(location.search)) {
    if (!SCENE_KEYS.includes(key)) {
      if (!hash.has(key)) hash.append(key, value === null ? "" : value);
    } else if (value !== null && !scene.has(key)) {
      scene.set(key, raw);
    }
  }
  if (configText !== null) scene.set("config", "config=" + configText);   // after O: the overlay drawn
  if (camera) {
    scene.set("campos", "campos=" + encodePoint(worldToLatLonAlt(view.position)));
    scene.set("lookat", "lookat=" + encodePoint(worldToLatLonAlt(view.target)));
    scene.set("quality", "quality=" + String(quality));   // as QString::number: 2, 0.5
  }
  const search = SCENE_KEYS.filter((k) => scene.has(k)).map((k) => scene.get(k)).join("&");
  const fragmentText = hash.toString();
  return location.pathname + (search ? "?" + search : "") + (fragmentText ? "#" + fragmentText : "");
}
let urlTimer = null, urlLast = 0;
function writeUrl() {
  urlTimer = null;
  urlLast = performance.now();
  history.replaceState(history.state, "", addressBar(true));
  exposed.urlState.written = (exposed.urlState.written || 0) + 1;
}
function scheduleUrl() {            // at most one replaceState per URL_THROTTLE_MS, the last one always
  if (urlTimer !== null) return;
  urlTimer = setTimeout(writeUrl, Math.max(0, URL_THROTTLE_MS - (performance.now() - urlLast)));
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
  // "/ortho/{z}/{x}/{y}.jpeg" -> relative to the page (as tiles/...), so a path prefix still works
  if (typeof meta.ortho === "string" && ["{z}", "{x}", "{y}"].every((k) => meta.ortho.includes(k))) {
    orthoPattern = meta.ortho.replace(/^\/+/, "");
    orthoAbsent = typeof meta.ortho_absent === "string" && meta.ortho_absent.includes("absent=204");
  }
  exposed.ortho.pattern = orthoPattern;
  return meta;
}
// config -> the axes wanted (urlstate.js AXIS_FIELDS) and the shared_config UBO (the pass fields
// the page does not draw stay 0 and are listed in urlState.ignored); date -> sun_light_dir at the
// camera. The UBO's variant fields follow the variants drawn (noteVariants).
async function applyUrlState() {
  const state = exposed.urlState;
  const page = configFromBuffer(sharedConfig());              // the page's defaults (Phong on)
  wanted = Object.fromEntries(Object.entries(AXIS_FIELDS).map(([axis, [, get]]) => [axis, get(page)]));
  const configText = query.get("config"), dateText = query.get("date");
  let overrides = {};
  if (configText !== null) {
    const config = await decodeConfig(configText);
    urlConfig = await decodeConfig(configText, false);
    wanted = Object.fromEntries(Object.entries(AXIS_FIELDS).map(([axis, [, get]]) => [axis, get(config)]));
    overrides = { ...config };
    for (const name of PASS_FIELDS) delete overrides[name];
    state.config = config;
  }
  effects = frameEffects(state.config || null, { ssao: pageParam("ssao"), shadows: pageParam("shadows"),
                                                 shadowmap: pageParam("shadowmap") });
  wanted = { ...wanted, ...effects.axes };
  state.passes = effects.ignored;       // passes asked for that the page does not draw
  state.effects = effects.sets;
  if (dateText !== null) {
    const { utcMs, zone } = decodeDate(dateText);
    const [lat, lon] = worldToLatLonAlt(view.position);
    const { azimuth, zenith } = suncalcAngles(utcMs / 1000, lat, lon);
    const dir = lightDirection(azimuth, zenith);
    overrides.sun_light_dir = [...dir, 0];
    state.sun = { utc: new Date(utcMs).toISOString(), zone, azimuth, zenith, dir, lat, lon };
  }
  for (const [axis, [setting, toAxis]] of Object.entries(PAGE_AXES)) {
    const raw = pageParam(setting);
    if (raw === null) continue;
    if (toAxis(raw) === undefined) throw new Error(`URL #${setting}=${raw}: unknown value`);
    wanted[axis] = toAxis(raw);
  }
  uboBase = overrides;
  state.ignored = state.passes ? [...state.passes] : [];
  renderer.upload("shared_config", sharedConfig(uboBase));
}

// the variants a sync drew: the UBO's variant fields as drawn, urlState.ignored, a console note
// for each field newly given up
let noted = "";
function noteVariants(frameSel) {
  const state = exposed.urlState;
  exposed.axes = normalizeAxes(frameSel.values);
  renderer.effects.configure(exposed.axes, effects,                   // the passes of these variants
                             configFromBuffer(sharedConfig(uboBase)).sun_light_dir);
  const fields = frameSel.dropped.map((axis) => (axis in PAGE_AXES ? `#${PAGE_AXES[axis][0]}` : AXIS_FIELDS[axis] ? AXIS_FIELDS[axis][0] : axis));
  state.ignored = [...(state.passes || []), ...fields];
  const v = frameSel.values;
  const curtain = (uboBase.curtain_settings || [1, 0, 150, 0]).slice();
  curtain[0] = v.CURTAIN_MODE;
  renderer.upload("shared_config", sharedConfig({ ...uboBase, overlay_mode: v.OVERLAY_MODE,
    overlay_postshading_enabled: v.OVERLAY_POSTSHADING, normal_mode: v.NORMAL_MODE,
    height_lines_enabled: v.HEIGHT_LINES ? 1 : 0, curtain_settings: curtain,
    ssao_enabled: v.SSAO_ENABLED === 1 ? 1 : 0, csm_enabled: v.CSM_ENABLED === 1 ? 1 : 0,   // the passes drawn
    ...(v.SSAO_ENABLED === 1 ? { ssao_kernel: v.SSAO_KERNEL_SIZE || 32 } : {}) }));
  const text = state.ignored.join(", ");
  if (text && text !== noted) {
    const lacking = frameSel.dropped.map((axis) => (axis in wanted ? `${axis}=${wanted[axis]}` : axis));
    console.info("view: URL config fields not drawn here:", text,
                 lacking.length ? `(the manifest lists no variant with ${lacking.join(", ")}: drawn at the default)` : "",
                 (state.passes || []).length ? "(shadow map thumbnails: not in this page)" : "");
  }
  noted = text;
}

// a page setting's axis (PAGE_AXES) from now on; the fragment says so; resolves to the axis drawn
async function setPageAxis(axis, value) {
  const [setting, toAxis] = PAGE_AXES[axis];
  const v = toAxis(value);
  if (v === undefined) throw new Error(`#${setting}=${value}: unknown value`);
  wanted = { ...wanted, [axis]: v };
  const hash = new URLSearchParams(location.hash.slice(1));
  hash.set(setting, value);
  history.replaceState(history.state, "", location.pathname + location.search + "#" + hash.toString());
  await schedule(true);
  requestFrame();
  return exposed.axes[axis];
}

async function setEffects(ssao, shadows) {
  const next = frameEffects(exposed.urlState.config || null, { ssao, shadows, shadowmap: pageParam("shadowmap") });
  for (const axis of Object.keys(effects.axes)) delete wanted[axis];   // back to the defaults first
  effects = next;
  wanted = { ...wanted, ...effects.axes };
  exposed.urlState.passes = effects.ignored;
  exposed.urlState.effects = effects.sets;
  const hash = new URLSearchParams(location.hash.slice(1));
  for (const [name, value] of [["ssao", ssao], ["shadows", shadows]]) {
    if (value) hash.set(name, value); else hash.delete(name);
  }
  history.replaceState(history.state, "", location.pathname + location.search + (hash.toString() ? "#" + hash : ""));
  await schedule(true);
  requestFrame();
  return effects.sets;
}

// the overlay (OVERLAY_MODE) drawn from now on; the address bar's config says so
async function setOverlay(mode) {
  if (!OVERLAY_ORDER.includes(mode)) throw new Error(`overlay ${mode}: want one of ${OVERLAY_ORDER.join(", ")}`);
  wanted = { ...wanted, OVERLAY_MODE: mode };
  const config = { ...(urlConfig || configFromBuffer(sharedConfig())), overlay_mode: mode };
  urlConfig = config;
  configText = await encodeConfig(config);
  exposed.urlState.overlay = mode;
  scheduleUrl();
  await schedule(true);
  return exposed.axes.OVERLAY_MODE;
}

window.addEventListener("keydown", (e) => {       // O / Shift+O: the desktop viewer's overlay keys
  if (e.ctrlKey || e.metaKey || e.altKey || e.key.toLowerCase() !== "o" || !renderer || fatal) return;
  e.preventDefault();
  const i = Math.max(0, OVERLAY_ORDER.indexOf(wanted.OVERLAY_MODE));
  const next = OVERLAY_ORDER[(i + (e.shiftKey ? -1 : 1) + OVERLAY_ORDER.length) % OVERLAY_ORDER.length];
  setOverlay(next).catch((err) => console.warn("view: overlay:", err.message || err));
});

// -- /events: revisions, build errors; a dropped stream (server restart) reconnects ------------
let events = null, retryMs = 500;
function connect() {
  const es = events = new EventSource("events?client=" + encodeURIComponent(client));
  es.addEventListener("open", () => { exposed.events = "open"; retryMs = 500; schedule(); });  // also after a restart
  es.addEventListener("revision", schedule);
  es.addEventListener("errors", (e) => {
    try { buildErrors = buildErrorText(JSON.parse(e.data).errors); } catch (err) { return; }
    showErrors();
  });
  es.addEventListener("error", () => {
    exposed.events = "reconnecting";
    if (es.readyState === EventSource.CLOSED && events === es) {   // the browser gave up: so do we, later
      setTimeout(connect, retryMs);
      retryMs = Math.min(retryMs * 2, 8000);
    }
  });
}

async function start() {
  body.dataset.state = "loading";
  try {
    quality = numberParam("quality", 0.5, 1e-3, 16);
    maxZoom = numberParam("maxzoom", 18, 0, 30);
    view = viewFromQuery(query);
    const tidy = addressBar(false);                  // the page's own keys out of the query at once
    if (tidy !== location.pathname + location.search + location.hash) history.replaceState(history.state, "", tidy);
    renderer = new Renderer(canvas);
    exposed.driver = renderer.driver();
    await applyUrlState();
    await tileMetadata();
    Object.assign(exposed.settings, { quality, maxZoom });
    canvas.addEventListener("webglcontextlost", (e) => { e.preventDefault(); fail(new Error("the WebGL context was lost")); });
    await syncPrograms();
    if (fatal) return;
    requestFrame();
    connect();
  } catch (err) {
    fail(err);
  }
}

start();
