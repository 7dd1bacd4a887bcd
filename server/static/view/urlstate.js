// urlstate.js: the original's URL keys that are not the camera (renderer/scene/urlstate.py):
//
//   config = base64url (no '=') of qCompress(payload): a 4-byte big-endian length (272), then a
//            zlib stream of shared_config in declaration order, big-endian, every float an
//            8-byte double (6 vec4 + 4 floats = 28) and every uint 4 bytes (12)
//   date   = YYYY-MM-DDThh:mm:ss[.fff][Z|+hh:mm], wall-clock time; without an offset it is read in
//            Europe/Vienna (the grossglockner preset's region, as `render --url` does)
// plus the sun at a date: the original's suncalc port (renderer/scene/sun.py suncalc_angles and
// light_direction), so sun_light_dir is what the desktop renderer computes for that instant.

const VEC4 = ["sun_light", "sun_light_dir", "amb_light", "material_color", "material_light_response",
  "curtain_settings"];
const FLOATS = ["overlay_strength", "ssao_falloff_to_value", "pad0", "pad1"];
const UINTS = ["phong_enabled", "wireframe_mode", "normal_mode", "overlay_mode", "overlay_postshading_enabled",
  "ssao_enabled", "ssao_kernel", "ssao_range_check", "ssao_blur_kernel_size", "height_lines_enabled",
  "csm_enabled", "overlay_shadowmaps_enabled"];
export const PAYLOAD_SIZE = 28 * 8 + 12 * 4;   // 272
const F32_MAX = 3.4028234663852886e38;
export const DEFAULT_ZONE = "Europe/Vienna";

// config text -> {field: number | [4 numbers]} (floats rounded to float32, as the UBO holds them;
// round = false keeps the doubles, so encodeConfig writes the same payload back)
export async function decodeConfig(text, round = true) {
  if (text.length > 1024) throw new Error(`URL config: ${text.length} characters (limit 1024)`);
  if (!/^[A-Za-z0-9_-]*={0,2}$/.test(text)) throw new Error("URL config: not URL-safe base64");
  const body = text.replace(/=+$/, "").replace(/-/g, "+").replace(/_/g, "/");
  if (body.length % 4 === 1) throw new Error("URL config: bad base64 length");
  let raw;
  try {
    raw = Uint8Array.from(atob(body + "=".repeat((4 - body.length % 4) % 4)), (c) => c.charCodeAt(0));
  } catch (err) {
    throw new Error(`URL config: bad base64 (${err.message})`);
  }
  if (raw.length < 6) throw new Error(`URL config: ${raw.length} bytes is too short for qCompress data`);
  const declared = new DataView(raw.buffer).getUint32(0, false);
  if (declared !== PAYLOAD_SIZE) {
    throw new Error(`URL config: qCompress header declares ${declared} bytes; shared_config is ${PAYLOAD_SIZE}`);
  }
  let payload;
  try {
    const stream = new Blob([raw.subarray(4)]).stream().pipeThrough(new DecompressionStream("deflate"));
    payload = new Uint8Array(await new Response(stream).arrayBuffer());
  } catch (err) {
    throw new Error(`URL config: bad zlib stream (${err.message || err})`);
  }
  if (payload.length !== PAYLOAD_SIZE) {
    throw new Error(`URL config: zlib stream inflates to ${payload.length} bytes, header says ${PAYLOAD_SIZE}`);
  }
  const dv = new DataView(payload.buffer, payload.byteOffset, payload.byteLength);
  const out = {};
  let pos = 0;
  const double = (name) => {
    const v = dv.getFloat64(pos, false);
    pos += 8;
    if (!Number.isFinite(v) || Math.abs(v) > F32_MAX) throw new Error(`URL config: ${name} = ${v} is not a finite float32`);
    return round ? Math.fround(v) : v;
  };
  for (const name of VEC4) out[name] = [0, 1, 2, 3].map(() => double(name));
  for (const name of FLOATS) out[name] = double(name);
  for (const name of UINTS) { out[name] = dv.getUint32(pos, false); pos += 4; }
  return out;
}

// -- date -------------------------------------------------------------------------------------
const DATE = /^(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2}):(\d{2})(\.\d{1,6})?(Z|[+-]\d{2}:\d{2})?$/;

function zoneOffsetMs(utcMs, zone) {   // zone's UTC offset at that instant (Intl, no tz database here)
  const parts = new Intl.DateTimeFormat("en-US", { timeZone: zone, hourCycle: "h23", year: "numeric",
    month: "2-digit", day: "2-digit", hour: "2-digit", minute: "2-digit", second: "2-digit" }).formatToParts(new Date(utcMs));
  const get = (type) => Number(parts.find((p) => p.type === type).value);
  const wall = Date.UTC(get("year"), get("month") - 1, get("day"), get("hour"), get("minute"), get("second"));
  return wall - Math.floor(utcMs / 1000) * 1000;
}

// date text -> {utcMs, zone}: the instant (a naive time is wall-clock time in `zone`)
export function decodeDate(text, zone = DEFAULT_ZONE) {
  const m = DATE.exec(text);
  if (!m) throw new Error(`URL date: want YYYY-MM-DDThh:mm:ss, got ${JSON.stringify(text)}`);
  const [y, mo, d, h, mi, s] = m.slice(1, 7).map(Number);
  const ms = m[7] ? Math.round(Number(m[7]) * 1000) : 0;
  const wall = Date.UTC(y, mo - 1, d, h, mi, s, ms);
  const check = new Date(wall);
  if (check.getUTCMonth() !== mo - 1 || check.getUTCDate() !== d || h > 23 || mi > 59 || s > 59) {
    throw new Error(`URL date: ${JSON.stringify(text)} is not a valid date and time`);
  }
  if (m[8] === "Z") return { utcMs: wall, zone: "UTC" };
  if (m[8]) {
    const sign = m[8][0] === "-" ? -1 : 1;
    const minutes = Number(m[8].slice(1, 3)) * 60 + Number(m[8].slice(4, 6));
    return { utcMs: wall - sign * minutes * 60000, zone: m[8] };
  }
  let utc = wall - zoneOffsetMs(wall, zone);
  utc = wall - zoneOffsetMs(utc, zone);           // the offset at the instant itself (clock changes)
  return { utcMs: utc, zone };
}

// -- sun: the original's suncalc port (sun.py suncalc_angles, light_direction) ----------------
export function suncalcAngles(utcSeconds, lat, lon) {
  const rad = Math.PI / 180;
  const d = utcSeconds / 86400.0 - 0.5 + 2440588 - 2451545;
  const e = rad * 23.4397;
  const m = rad * (357.5291 + 0.98560028 * d);
  const c = rad * (1.9148 * Math.sin(m) + 0.02 * Math.sin(2 * m) + 0.0003 * Math.sin(3 * m));
  const lam = m + c + rad * 102.9372 + Math.PI;
  const dec = Math.asin(Math.sin(e) * Math.sin(lam));
  const ra = Math.atan2(Math.sin(lam) * Math.cos(e), Math.cos(lam));
  const h = rad * (280.16 + 360.9856235 * d) + rad * lon - ra;
  const phi = rad * lat;
  const az = Math.atan2(Math.sin(h), Math.cos(h) * Math.sin(phi) - Math.tan(dec) * Math.cos(phi));
  const alt = Math.asin(Math.sin(phi) * Math.sin(dec) + Math.cos(phi) * Math.cos(dec) * Math.cos(h));
  const azimuth = (((az / rad + 180.0) % 360.0) + 360.0) % 360.0;
  return { azimuth, zenith: 90.0 - alt / rad };
}

export function lightDirection(azimuth, zenith) {
  const phi = (360.0 - azimuth - 270.0) * Math.PI / 180, theta = zenith * Math.PI / 180;
  const v = [-Math.sin(theta) * Math.cos(phi), -Math.sin(theta) * Math.sin(phi), -Math.cos(theta)];
  const n = Math.hypot(...v);
  return v.map((x) => x / n);
}

// -- config <-> the variants the page draws -----------------------------------------------------
// The config fields that pick a variant, as `render --url` maps them (render_url.py
// settings_from_config -> RenderSettings.axis_values): axis -> [field, config -> axis value].
export const AXIS_FIELDS = {
  OVERLAY_MODE: ["overlay_mode", (c) => c.overlay_mode],
  OVERLAY_POSTSHADING: ["overlay_postshading_enabled", (c) => (c.overlay_postshading_enabled ? 1 : 0)],
  NORMAL_MODE: ["normal_mode", (c) => c.normal_mode],
  HEIGHT_LINES: ["height_lines_enabled", (c) => (c.height_lines_enabled ? 1 : 0)],
  CURTAIN_MODE: ["curtain_settings", (c) => Math.trunc(c.curtain_settings[0])],
};
// the fields of passes (SSAO, cascaded shadow maps and their thumbnails): not taken into the UBO
// as given; the page writes ssao_enabled as it draws (effects.js picks the sets and lists what
// it does not draw, the cascades, in urlState.ignored)
export const PASS_FIELDS = ["ssao_enabled", "csm_enabled", "overlay_shadowmaps_enabled"];
// shaders/programs.toml's `when` constraints on the axes above (the served manifest does not carry
// them; tests/server/test_view_variants.py checks this copy): an axis whose constraint fails keeps
// its default, as SceneModel.normalize does for the desktop renderer
export const CONSTRAINTS = {"OVERLAY_POSTSHADING": {"default": 0, "when": {"OVERLAY_MODE": [100, 101, 102, 103]}}};

export function normalizeAxes(values) {
  const out = { ...values };
  for (const [axis, { default: fallback, when }] of Object.entries(CONSTRAINTS)) {
    if (!(axis in out) || out[axis] === fallback) continue;
    if (!Object.entries(when).every(([other, allowed]) => allowed.includes(other in out ? out[other] : NaN))) {
      out[axis] = fallback;
    }
  }
  return out;
}

// the shared_config UBO (render.js sharedConfig's 160 bytes) -> the config fields
export function configFromBuffer(buf) {
  const f = new Float32Array(buf), u = new Uint32Array(buf), out = {};
  VEC4.forEach((name, i) => { out[name] = Array.from(f.subarray(i * 4, i * 4 + 4)); });
  FLOATS.forEach((name, i) => { out[name] = f[24 + i]; });
  UINTS.forEach((name, i) => { out[name] = u[28 + i]; });
  return out;
}

// the config fields -> config text (decodeConfig's inverse; urlstate.py encode_config's format:
// qCompress = 4-byte big-endian length + a zlib stream, base64url without '=')
export async function encodeConfig(config) {
  const dv = new DataView(new ArrayBuffer(PAYLOAD_SIZE));
  let pos = 0;
  for (const name of VEC4) for (let k = 0; k < 4; k++) { dv.setFloat64(pos, config[name][k], false); pos += 8; }
  for (const name of FLOATS) { dv.setFloat64(pos, config[name] || 0, false); pos += 8; }
  for (const name of UINTS) { dv.setUint32(pos, config[name] >>> 0, false); pos += 4; }
  const stream = new Blob([dv.buffer]).stream().pipeThrough(new CompressionStream("deflate"));
  const zlib = new Uint8Array(await new Response(stream).arrayBuffer());
  const raw = new Uint8Array(4 + zlib.length);
  new DataView(raw.buffer).setUint32(0, PAYLOAD_SIZE, false);
  raw.set(zlib, 4);
  let bin = "";
  for (const b of raw) bin += String.fromCharCode(b);
  return btoa(bin).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}
