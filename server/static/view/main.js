// main.js: the /view page: manifest -> programs (es300, the variants the URL's config picks) ->
// camera from the URL -> tiles (selection, GET tiles/{z}/{x}/{y}.png, and where metadata.json
// names an `ortho` pattern, the tile's photo GET ortho/{z}/{x}/{y}.jpeg as its albedo) -> frames; orbit and zoom
// with the mouse, O / Shift+O cycle the overlays (as the desktop viewer; the address bar's config
// follows). This module wires the page: start, the frame loop, input, /events and
// window.shaderkitView; the parts are pageurl.js (the URL, the address bar, the page settings),
// programs.js (manifest -> variants -> compiled programs, /diagnostics reports, error texts) and
// fetching.js (heights, apron neighbours, ortho photos).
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
// Hot reload: /events (Server-Sent Events) -> manifest.json -> the changed programs compiled and
// swapped in between two frames (programs.js); a failed one keeps its last good program drawn and
// its mapped error shown until a good revision. A server restart (new epoch) is found by
// reconnecting and re-reading the manifest.

import { Camera, add, encodePoint, length, scale, sub, viewFromQuery, worldToLatLonAlt } from "./camera.js";
import { Renderer, sharedConfig } from "./render.js";
import { selectTiles, tileKey } from "./tiles.js";
import { configFromBuffer, encodeConfig } from "./urlstate.js";
import { frameEffects } from "./effects.js";
import { PAGE_AXES, PageUrl, urlSettings } from "./pageurl.js";
import { ProgramSync, buildErrorText } from "./programs.js";
import { TileFetcher } from "./fetching.js";

const OVERLAY_ORDER = [0, 1, 2, 3, 4, 5, 100, 101, 102, 103];   // scene/settings.py OVERLAYS (O, Shift+O)

const body = document.body;
const canvas = document.getElementById("view");
const message = document.getElementById("message");
const url = new PageUrl({ scene: () => ({ position: view.position, target: view.target, quality }),
                          written: () => { exposed.urlState.written = (exposed.urlState.written || 0) + 1; } });
const client = url.client;
const exposed = window.shaderkitView = {
  glError: null, frames: 0, tiles: 0, camera: null, missing: 0, driver: null, reports: [], timings: [],
  events: "connecting", urlState: {}, settings: { client },
  viewPoints: () => view && { campos: worldToLatLonAlt(view.position), lookat: worldToLatLonAlt(view.target) },
  readSky: () => renderer.readSky(), terrainShare: () => renderer.terrainShare(),
  meanColour: () => renderer.meanColour(),
  ortho: { pattern: null, loaded: 0, missing: 0, failed: 0 },
  albedoKinds: () => renderer.albedoKinds(),
  // the height apron: tiles drawn with it / loaded without it yet, neighbour fetches waiting
  aprons: () => ({ made: [...renderer.tiles.values()].filter((t) => t.apron).length, waiting: fetcher.aprons.waiting,
                   fetching: fetcher.neighbourPending.size }),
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
    programs.uboBase = { ...programs.uboBase, phong_enabled: on ? 1 : 0 };
    await programs.schedule(true);
    requestFrame();
    return programs.uboBase.phong_enabled;
  },
};

let renderer = null, view = null, fatal = false, lastFrame = null;
let programs = null;                  // the ProgramSync (programs.js), made with the renderer
let fetcher = null;                   // the TileFetcher (fetching.js), made with the renderer
let frameQueued = false, readyOnce = false;
let urlConfig = null;                 // the URL's config fields (doubles as given), or null

function fail(err) {                  // fatal: the page stops drawing
  fatal = true;
  body.dataset.state = "error";
  message.textContent = String(err && err.message ? err.message : err);
  message.hidden = false;
  console.warn("view:", message.textContent);   // a warning: the page shows it, tests read the state
}

const blocked = () => fatal || !!programs.shaderErrors || !!programs.buildErrors;

function showErrors() {               // the overlay for shader / build errors (not fatal ones)
  if (fatal) return;
  const text = programs.errorText();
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
  if (!renderer || !programs.complete()) return;
  try {
    const cam = camera();
    const select = { quality, maxZoom, maxTiles: 512, canRefine: (t) => fetcher.canRefine(t) };
    const selected = selectTiles(cam, select)
      .filter((t) => !fetcher.outside(t)).map((t) => ({ ...t, key: tileKey(t) }));
    const wanted = selected.filter((t) => !fetcher.loaded.has(t.key) && !fetcher.isMissing(t));
    fetcher.want(wanted);
    const drawable = selected.filter((t) => fetcher.loaded.has(t.key));
    lastFrame = { cam, drawable };
    const t0 = performance.now();
    const drawn = renderer.draw(cam, drawable);
    if (programs.timing) {                         // the few frames after a revision: timed
      renderer.sync();
      if (programs.frameTimed(performance.now() - t0)) requestFrame();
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
    if (wanted.length === 0 && fetcher.idle() && !fatal) {
      const again = selectTiles(cam, select).filter((t) => !fetcher.outside(t));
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
  url.scheduleWrite();
}

function zoom(deltaY) {
  const offset = sub(view.position, view.target);
  const factor = Math.min(Math.max(Math.exp(deltaY * 0.001), 0.5), 2.0);
  const next = scale(offset, factor);
  if (length(next) > 10 && length(next) < 2e6) view.position = add(view.target, next);
  requestFrame();
  url.scheduleWrite();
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
let quality = 0.5, maxZoom = 18;

// the URL's scene and page settings (pageurl.js urlSettings) -> what the programs want, the
// shared_config UBO
async function applyUrlState() {
  const settings = await urlSettings(url, view.position, exposed.urlState);
  programs.wanted = settings.wanted;
  programs.effects = settings.effects;
  programs.uboBase = settings.uboBase;
  urlConfig = settings.urlConfig;
  renderer.upload("shared_config", sharedConfig(programs.uboBase));
}

// a page setting's axis (PAGE_AXES) from now on; the fragment says so; resolves to the axis drawn
async function setPageAxis(axis, value) {
  const [setting, toAxis] = PAGE_AXES[axis];
  const v = toAxis(value);
  if (v === undefined) throw new Error(`#${setting}=${value}: unknown value`);
  programs.wanted = { ...programs.wanted, [axis]: v };
  url.setFragment({ [setting]: value });
  await programs.schedule(true);
  requestFrame();
  return exposed.axes[axis];
}

async function setEffects(ssao, shadows) {
  const next = frameEffects(exposed.urlState.config || null, { ssao, shadows, shadowmap: url.param("shadowmap") });
  const wanted = programs.wanted;
  for (const axis of Object.keys(programs.effects.axes)) delete wanted[axis];   // back to the defaults first
  programs.effects = next;
  programs.wanted = { ...wanted, ...next.axes };
  exposed.urlState.passes = next.ignored;
  exposed.urlState.effects = next.sets;
  url.setFragment({ ssao, shadows });
  await programs.schedule(true);
  requestFrame();
  return programs.effects.sets;
}

// the overlay (OVERLAY_MODE) drawn from now on; the address bar's config says so
async function setOverlay(mode) {
  if (!OVERLAY_ORDER.includes(mode)) throw new Error(`overlay ${mode}: want one of ${OVERLAY_ORDER.join(", ")}`);
  programs.wanted = { ...programs.wanted, OVERLAY_MODE: mode };
  const config = { ...(urlConfig || configFromBuffer(sharedConfig())), overlay_mode: mode };
  urlConfig = config;
  url.configText = await encodeConfig(config);
  exposed.urlState.overlay = mode;
  url.scheduleWrite();
  await programs.schedule(true);
  return exposed.axes.OVERLAY_MODE;
}

window.addEventListener("keydown", (e) => {       // O / Shift+O: the desktop viewer's overlay keys
  if (e.ctrlKey || e.metaKey || e.altKey || e.key.toLowerCase() !== "o" || !renderer || fatal) return;
  e.preventDefault();
  const i = Math.max(0, OVERLAY_ORDER.indexOf(programs.wanted.OVERLAY_MODE));
  const next = OVERLAY_ORDER[(i + (e.shiftKey ? -1 : 1) + OVERLAY_ORDER.length) % OVERLAY_ORDER.length];
  setOverlay(next).catch((err) => console.warn("view: overlay:", err.message || err));
});

// -- /events: revisions, build errors; a dropped stream (server restart) reconnects ------------
let events = null, retryMs = 500;
function connect() {
  const es = events = new EventSource("events?client=" + encodeURIComponent(client));
  es.addEventListener("open", () => { exposed.events = "open"; retryMs = 500; programs.schedule(); });  // also after a restart
  es.addEventListener("revision", () => programs.schedule());
  es.addEventListener("errors", (e) => {
    try { programs.buildErrors = buildErrorText(JSON.parse(e.data).errors); } catch (err) { return; }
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
    quality = url.number("quality", 0.5, 1e-3, 16);
    maxZoom = url.number("maxzoom", 18, 0, 30);
    view = viewFromQuery(url.query);
    const tidy = url.addressBar(false);              // the page's own keys out of the query at once
    if (tidy !== location.pathname + location.search + location.hash) history.replaceState(history.state, "", tidy);
    renderer = new Renderer(canvas);
    programs = new ProgramSync({ renderer, exposed, client, canvas, body, requestFrame, fail, showErrors });
    fetcher = new TileFetcher({ renderer, ortho: exposed.ortho, requestFrame, fail });
    exposed.driver = renderer.driver();
    await applyUrlState();
    await fetcher.tileMetadata();
    maxZoom = Math.min(maxZoom, fetcher.sourceMaxZoom);
    Object.assign(exposed.settings, { quality, maxZoom });
    canvas.addEventListener("webglcontextlost", (e) => { e.preventDefault(); fail(new Error("the WebGL context was lost")); });
    await programs.sync();
    if (fatal) return;
    requestFrame();
    connect();
  } catch (err) {
    fail(err);
  }
}

start();
