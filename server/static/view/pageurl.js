// pageurl.js: the /view page's URL: the scene the query gives (the original's keys), the page's
// own settings in the fragment, and the address bar the page writes as the view changes.
//
// The address bar's query holds the original's keys only (renderer/scene/urlstate.py KEYS), so
// `cli.py url decode` and `render --url` read the page's URL; the page's own settings (client,
// maxzoom, ssao, shadows, shadowmap, pipeline) live in the fragment:
// /view?campos=...&lookat=...#client=me&maxzoom=12 (read from the query too, for older links, and
// moved to the fragment when the page writes its URL). campos / lookat / quality follow the view
// (history.replaceState, at most one per URL_THROTTLE_MS); config follows the overlay drawn.

import { encodePoint, worldToLatLonAlt } from "./camera.js";
import { sharedConfig } from "./render.js";
import { AXIS_FIELDS, PASS_FIELDS, configFromBuffer, decodeConfig, decodeDate, lightDirection,
  suncalcAngles } from "./urlstate.js";
import { frameEffects } from "./effects.js";

const SCENE_KEYS = ["config", "campos", "lookat", "date", "quality"];
const URL_THROTTLE_MS = 250;
// page settings that pick an axis (the fragment: #pipeline=forward, the report's comparison; not a
// field of the original's config): axis -> [setting, value -> axis value]
export const PAGE_AXES = { FORWARD_SHADING: ["pipeline", (v) => ({ deferred: 0, forward: 1 })[v]] };

// the query's parts as urlstate.py reads them: split on '&' and the first '=', percent-decoded
// ('+' stays '+', unlike URLSearchParams); raw keeps each part's text as it is
export function splitQuery(search) {
  const decode = (text) => { try { return decodeURIComponent(text); } catch (err) { return text; } };
  return search.replace(/^\?/, "").split("&").filter(Boolean).map((raw) => {
    const i = raw.indexOf("=");
    return { raw, key: decode(i < 0 ? raw : raw.slice(0, i)), value: i < 0 ? null : decode(raw.slice(i + 1)) };
  });
}
export function sceneQuery(search) {       // {get(key) -> the first value or null}
  const found = new Map();
  for (const { key, value } of splitQuery(search)) if (value !== null && !found.has(key)) found.set(key, value);
  return { get: (key) => (found.has(key) ? found.get(key) : null) };
}

export class PageUrl {
  // the URL as the page was loaded; scene() -> {position, target, quality}: the view the address
  // bar follows; written(): after each address bar write
  constructor({ scene, written }) {
    this.query = sceneQuery(location.search);
    this.fragment = new URLSearchParams(location.hash.slice(1));
    this.client = (this.param("client") || "view-" + Math.random().toString(16).slice(2, 10))
      .replace(/[^\w.:@+\- ]/g, "_").slice(0, 64);
    this.configText = null;              // the config the page wrote (after O), else the URL's stays
    this.scene = scene;
    this.written = written;
    this.timer = null;
    this.last = 0;
  }

  param(name) {                          // a page setting: the fragment's, else the query's, or null
    return this.fragment.has(name) ? this.fragment.get(name) : this.query.get(name);
  }

  number(name, fallback, lo, hi) {
    const raw = SCENE_KEYS.includes(name) ? this.query.get(name) : this.param(name);
    if (raw === null) return fallback;
    const value = Number(raw);
    if (!Number.isFinite(value) || value < lo || value > hi) throw new Error(`URL ${name}: want ${lo}..${hi}, got ${raw}`);
    return value;
  }

  // the address bar for now: the query keeps the original's keys in their order (config, date
  // as given); any other part (client, maxzoom, a typo) moves to the fragment, where the decoder
  // does not look; camera: campos / lookat / quality from scene()
  addressBar(camera) {
    const scene = new Map(), hash = new URLSearchParams(location.hash.slice(1));
    for (const { raw, key, value } of splitQuery(location.search)) {
      if (!SCENE_KEYS.includes(key)) {
        if (!hash.has(key)) hash.append(key, value === null ? "" : value);
      } else if (value !== null && !scene.has(key)) {
        scene.set(key, raw);
      }
    }
    if (this.configText !== null) scene.set("config", "config=" + this.configText);   // after O: the overlay drawn
    if (camera) {
      const { position, target, quality } = this.scene();
      scene.set("campos", "campos=" + encodePoint(worldToLatLonAlt(position)));
      scene.set("lookat", "lookat=" + encodePoint(worldToLatLonAlt(target)));
      scene.set("quality", "quality=" + String(quality));   // as QString::number: 2, 0.5
    }
    const search = SCENE_KEYS.filter((k) => scene.has(k)).map((k) => scene.get(k)).join("&");
    const fragmentText = hash.toString();
    return location.pathname + (search ? "?" + search : "") + (fragmentText ? "#" + fragmentText : "");
  }

  write() {
    this.timer = null;
    this.last = performance.now();
    history.replaceState(history.state, "", this.addressBar(true));
    this.written();
  }

  scheduleWrite() {            // at most one replaceState per URL_THROTTLE_MS, the last one always
    if (this.timer !== null) return;
    this.timer = setTimeout(() => this.write(), Math.max(0, URL_THROTTLE_MS - (performance.now() - this.last)));
  }

  // the fragment's settings changed now ({name: value}; a value that is empty or null: removed)
  setFragment(changes) {
    const hash = new URLSearchParams(location.hash.slice(1));
    for (const [name, value] of Object.entries(changes)) {
      if (value) hash.set(name, value); else hash.delete(name);
    }
    history.replaceState(history.state, "", location.pathname + location.search + (hash.toString() ? "#" + hash : ""));
  }
}

// config -> the axes wanted (urlstate.js AXIS_FIELDS) and the shared_config UBO's overrides (the
// pass fields the page does not draw stay 0 and are listed in urlState.ignored); date ->
// sun_light_dir at the camera (position); the fragment's #ssao / #shadows / #shadowmap and
// PAGE_AXES settings. Fills state (window.shaderkitView.urlState); resolves to {wanted, urlConfig
// (the config's fields as given, or null), effects (effects.js frameEffects), uboBase}. The UBO's
// variant fields follow the variants drawn (programs.js noteVariants).
export async function urlSettings(url, position, state) {
  const page = configFromBuffer(sharedConfig());              // the page's defaults (Phong on)
  let wanted = Object.fromEntries(Object.entries(AXIS_FIELDS).map(([axis, [, get]]) => [axis, get(page)]));
  const configText = url.query.get("config"), dateText = url.query.get("date");
  let overrides = {}, urlConfig = null;
  if (configText !== null) {
    const config = await decodeConfig(configText);
    urlConfig = await decodeConfig(configText, false);
    wanted = Object.fromEntries(Object.entries(AXIS_FIELDS).map(([axis, [, get]]) => [axis, get(config)]));
    overrides = { ...config };
    for (const name of PASS_FIELDS) delete overrides[name];
    state.config = config;
  }
  const effects = frameEffects(state.config || null, { ssao: url.param("ssao"), shadows: url.param("shadows"),
                                                       shadowmap: url.param("shadowmap") });
  wanted = { ...wanted, ...effects.axes };
  state.passes = effects.ignored;       // passes asked for that the page does not draw
  state.effects = effects.sets;
  if (dateText !== null) {
    const { utcMs, zone } = decodeDate(dateText);
    const [lat, lon] = worldToLatLonAlt(position);
    const { azimuth, zenith } = suncalcAngles(utcMs / 1000, lat, lon);
    const dir = lightDirection(azimuth, zenith);
    overrides.sun_light_dir = [...dir, 0];
    state.sun = { utc: new Date(utcMs).toISOString(), zone, azimuth, zenith, dir, lat, lon };
  }
  for (const [axis, [setting, toAxis]] of Object.entries(PAGE_AXES)) {
    const raw = url.param(setting);
    if (raw === null) continue;
    if (toAxis(raw) === undefined) throw new Error(`URL #${setting}=${raw}: unknown value`);
    wanted[axis] = toAxis(raw);
  }
  state.ignored = state.passes ? [...state.passes] : [];
  return { wanted, urlConfig, effects, uboBase: overrides };
}
