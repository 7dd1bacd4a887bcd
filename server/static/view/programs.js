// programs.js: the /view page's programs: manifest.json -> the variants the wanted axes pick ->
// GET blob/<hash> -> compiled by WebGL2 (render.js compileProgram) -> installed between two
// frames; every compile's logs, and the frame timings after each revision, posted to
// /diagnostics (POST, same origin) as /live does; shader and build errors as the page shows them.
// The page owns one ProgramSync; its wanted / effects / uboBase are what the URL and the page's
// setters ask for.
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
// The fragment's #pipeline=forward (a page setting: the original's config has no such field,
// pageurl.js PAGE_AXES) asks for the FORWARD_SHADING variants, drawn as render.js's forward
// frame where served and allowed (else deferred, "#pipeline" listed in urlState.ignored).
//
// Hot reload (a revision from /events: schedule()): only the programs whose identity (the
// variant's `program` hash) changed are compiled; all of a revision's good programs are swapped
// in together, between two frames; a failed one keeps its last good program drawn and its mapped
// error (POST /diagnostics answers file:line:col and the source line) shown until a good
// revision. After a server restart (new epoch) the kept programs are reported again.

import { sharedConfig } from "./render.js";
import { AXIS_FIELDS, configFromBuffer, normalizeAxes } from "./urlstate.js";
import { MATRIX_FORMAT, defaultVariant, stageSource, variantFor } from "./variants.js";
import { EFFECT_PROGRAMS, dropEffect, effectPrograms, frameEffects, manifestProgram } from "./effects.js";
import { PAGE_AXES } from "./pageurl.js";

const TARGET = "es300";
const PROGRAMS = ["atmosphere_bg", "tile", "compose"];
const TIMED_FRAMES = 5;          // frames timed (draw + renderer.sync(): the GPU done) after each revision
// the axes given up first when the manifest lacks a variant (the overlay last)
const FALLBACK_ORDER = ["FORWARD_SHADING", "CURTAIN_MODE", "HEIGHT_LINES", "NORMAL_MODE", "OVERLAY_POSTSHADING",
  "OVERLAY_MODE"];
const forwardDrawn = (variant) => /(^|,)FORWARD_SHADING=1(,|$)/.test(variant || "");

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

export function buildErrorText(errors) {
  if (!Array.isArray(errors) || !errors.length) return "";
  return "the server's build failed (the last good revision stays served):\n" + errors.map(describe).join("\n");
}

function logFields(logs, link, extra = "") {   // {logs} per stage, or one program-level {log}
  if (Object.keys(logs).length) {
    if (!extra) return { logs };
    const stage = "fragment" in logs ? "fragment" : Object.keys(logs)[0];
    return { logs: { ...logs, [stage]: logs[stage].replace(/\n?$/, "\n") + extra } };
  }
  return { log: [link, extra].filter(Boolean).join("\n") };
}

export class ProgramSync {
  // renderer: the page's Renderer; exposed: window.shaderkitView (driver, reports, programs, axes,
  // urlState, tiles, timings); client: the page's client name; canvas: the frame's size in the
  // timing note; body: its dataset gets epoch and revision; requestFrame(); fail(err): fatal;
  // showErrors(): after the error texts changed
  constructor({ renderer, exposed, client, canvas, body, requestFrame, fail, showErrors }) {
    Object.assign(this, { renderer, exposed, client, canvas, body, requestFrame, fail, showErrors });
    this.texts = new Map();              // blob hash -> text
    this.revision = 0;
    this.epoch = null;
    this.installed = {};                 // program name -> {hash, variant, logs, link, revision} drawn now
    this.linked = new Map();             // program hash -> {program, logs}: every good program compiled
    this.lastDoc = null;                 // the newest manifest read
    this.wanted = {};                    // axis -> value the URL / the O key asks for
    this.uboBase = {};                   // shared_config overrides but the variant fields (config, date)
    this.effects = frameEffects(null);   // the AO / shadow sets wanted (effects.js)
    this.shaderErrors = "";
    this.buildErrors = "";
    this.timing = null;                  // {revision, samples: [ms]} while frames are timed
    this.syncing = false;
    this.syncAgain = false;
    this.syncFetch = false;
    this.noted = "";
  }

  complete() {                         // every program a frame needs is installed
    return PROGRAMS.every((n) => this.renderer.programs[n]);
  }

  errorText() {                        // the build and shader errors shown, or ""
    return [this.buildErrors, this.shaderErrors].filter(Boolean).join("\n\n");
  }

  async blob(hash) {
    if (!this.texts.has(hash)) {
      const resp = await fetch("blob/" + hash);
      if (!resp.ok) throw new Error(`GET blob/${hash} answered ${resp.status}`);
      this.texts.set(hash, await resp.text());
    }
    return this.texts.get(hash);
  }

  // POST /diagnostics (same origin): one program's logs; answers the mapped diagnostics or null
  async post({ kind = "compile", ...doc }) {
    const driver = this.exposed.driver || {};
    const full = { client: this.client, target: TARGET, vendor: driver.vendor, renderer: driver.renderer, ...doc };
    try {
      const resp = await fetch("diagnostics", { method: "POST", headers: { "Content-Type": "application/json" },
                                                body: JSON.stringify(full), credentials: "same-origin" });
      const answer = resp.ok ? await resp.json() : null;
      this.exposed.reports.push({ program: doc.program, revision: doc.revision, kind,
                                  status: resp.status });
      return answer ? answer.diagnostics || [] : null;
    } catch (err) {
      this.exposed.reports.push({ program: doc.program, revision: doc.revision, kind, status: 0 });
      return null;
    }
  }

  async reportCompile(name, variant, result, rev) {
    return this.post({ revision: rev, program: manifestProgram(name), variant, ...logFields(result.logs, result.link) });
  }

  // one sync at a time; a revision (or an overlay key) during one runs another. reuse: the variants
  // changed, not the revision: the last manifest read is used again
  async schedule(reuse = false) {
    this.syncFetch = this.syncFetch || reuse !== true;
    if (this.syncing) { this.syncAgain = true; return; }
    this.syncing = true;
    try {
      do {
        this.syncAgain = false;
        const fetchIt = this.syncFetch;
        this.syncFetch = false;
        if (await this.sync(!fetchIt)) this.requestFrame();
      } while (this.syncAgain);
    } catch (err) {
      if (!this.complete()) this.fail(err);
      else console.warn("view: reload:", err.message || err);   // e.g. the server is restarting
    } finally {
      this.syncing = false;
    }
  }

  // the frame's variants in doc for the wanted axis values: {values (the axes drawn, one value per
  // axis), rows: {program: variants.js row}, dropped: [axis the manifest has no variant for]}
  resolveFrame(doc, want) {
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
      const effect = dropEffect(values, lacking, doc.programs[lacking].axes || {}, this.effects);   // a pass first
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

  // a program from `linked` becomes `name` (render.js install() deletes the one it replaces: the
  // cache owns them, so it is told of none; programs no manifest lists any more are deleted here)
  use(name, program) {
    this.renderer.programs[name] = null;
    this.renderer.install(name, program);
  }

  // manifest.json (or, reuse, the last one read) -> the wanted variants compiled and installed;
  // true where anything was installed
  async sync(reuse = false) {
    const renderer = this.renderer, installed = this.installed;
    let doc = reuse ? this.lastDoc : null;
    if (!doc) {
      const resp = await fetch("manifest.json", { cache: "no-store" });
      if (!resp.ok) throw new Error(`GET manifest.json answered ${resp.status}`);
      doc = await resp.json();
      this.buildErrors = buildErrorText(doc.errors);
    }
    const frameSel = this.resolveFrame(doc, this.wanted);     // either manifest format (variants.js)
    const sameRevision = doc.revision === this.revision && doc.epoch === this.epoch;
    const names = Object.keys(frameSel.rows);      // PROGRAMS and the effects' passes (effects.js)
    if (sameRevision && names.every((n) => installed[n] && installed[n].hash === frameSel.rows[n].program)) {
      this.noteVariants(frameSel);
      this.showErrors();
      return false;
    }
    this.lastDoc = doc;
    const newEpoch = doc.epoch !== this.epoch;
    const compiled = [];
    for (const name of names) {
      const target = frameSel.rows[name];
      const variant = target.variant;
      if (installed[name] && installed[name].hash === target.program) continue;   // same identity: kept
      const have = this.linked.get(target.program);
      if (have) {                                   // compiled before (another overlay, an older revision)
        compiled.push({ name, variant, hash: target.program, cached: true,
                        result: { ok: true, program: have.program, logs: have.logs, link: "" } });
        continue;
      }
      const sources = {};
      for (const [stage, hash] of Object.entries(target.stages)) {
        sources[stage] = stageSource(doc, hash, await this.blob(hash), target.values);
      }
      const result = renderer.compileProgram(sources);
      if (result.ok) this.linked.set(target.program, { program: result.program, logs: result.logs });
      compiled.push({ name, variant, hash: target.program, result });
    }
    // the swap: every good program of this revision at once (no frame runs inside this task)
    for (const c of compiled) {
      if (!c.result.ok) continue;
      this.use(c.name, c.result.program);
      installed[c.name] = { hash: c.hash, variant: c.variant, logs: c.result.logs, link: "", revision: doc.revision };
    }
    renderer.forward = forwardDrawn(installed.tile && installed.tile.variant);   // the frame its programs draw
    const served = servedPrograms(doc), drawn = new Set(Object.values(installed).map((i) => i.hash));
    for (const [hash, { program }] of this.linked) {
      if (!served.has(hash) && !drawn.has(hash)) { renderer.gl.deleteProgram(program); this.linked.delete(hash); }
    }
    this.exposed.programs = Object.fromEntries(Object.entries(installed).map(([n, i]) => [n, { hash: i.hash, variant: i.variant }]));
    this.noteVariants(frameSel);
    const revisionChanged = !sameRevision;
    this.revision = doc.revision;
    this.epoch = doc.epoch;
    this.body.dataset.epoch = this.epoch;
    this.body.dataset.revision = String(this.revision);
    // driver reports: every recompiled program; after a server restart the kept ones again
    const reports = compiled.map((c) => (c.cached ? Promise.resolve(null) : this.reportCompile(c.name, c.variant, c.result, this.revision)));
    if (newEpoch) {
      for (const name of PROGRAMS) {
        if (installed[name] && !compiled.some((c) => c.name === name)) {
          reports.push(this.reportCompile(name, installed[name].variant, { logs: installed[name].logs, link: "" }, this.revision));
        }
      }
    }
    const answers = await Promise.all(reports);
    const errors = [];
    compiled.forEach((c, i) => {
      if (c.result.ok) return;
      const mapped = (answers[i] || []).filter((d) => d.severity === "error");
      errors.push(`${c.name} (${c.variant || "default"}) failed to ${c.result.link ? "link" : "compile"} ` +
                  `at revision ${this.revision}${installed[c.name] ? " (the last good one is drawn)" : ""}:\n` +
                  (mapped.length ? mapped.map(describe).join("\n")
                    : c.result.link || Object.values(c.result.logs).join("\n")));
    });
    if (errors.length && !this.complete()) throw new Error(errors.join("\n"));
    this.shaderErrors = errors.join("\n\n");   // a still broken program is compiled again: its error stays
    this.showErrors();
    if (revisionChanged) this.timing = { revision: this.revision, samples: [] };   // a few timed frames, then the frame report
    return true;
  }

  // a timed frame's ms (while `timing` is set); true: time another frame
  frameTimed(ms) {
    const t = this.timing;
    t.samples.push(ms);
    if (t.samples.length < TIMED_FRAMES) return true;
    this.reportTimings(t);
    this.timing = null;
    return false;
  }

  // the frame report: the compose program's logs with the frame timings as a note line
  reportTimings(t) {
    const c = this.installed.compose;
    if (!c) return;
    const ms = t.samples.slice().sort((a, b) => a - b);
    const median = ms[ms.length >> 1];
    const note = `view frame timings at revision ${t.revision}: ${ms.length} frames, draw + gl.finish + 1-pixel readPixels ` +
      `${t.samples.map((v) => v.toFixed(1)).join(" ")} ms (median ${median.toFixed(1)} ms), ` +
      `${this.canvas.width}x${this.canvas.height} px, ${this.exposed.tiles} tiles`;
    this.exposed.timings.push({ revision: t.revision, samples: t.samples, median });
    if (t.revision !== this.revision) return;          // a newer revision times its own frames
    this.post({ revision: t.revision, program: "compose", variant: c.variant, kind: "frames",
                ...logFields(c.logs, c.link, note) });
  }

  // the variants a sync drew: the UBO's variant fields as drawn, urlState.ignored, a console note
  // for each field newly given up
  noteVariants(frameSel) {
    const exposed = this.exposed, state = exposed.urlState, uboBase = this.uboBase;
    exposed.axes = normalizeAxes(frameSel.values);
    this.renderer.effects.configure(exposed.axes, this.effects,                   // the passes of these variants
                                    configFromBuffer(sharedConfig(uboBase)).sun_light_dir);
    const fields = frameSel.dropped.map((axis) => (axis in PAGE_AXES ? `#${PAGE_AXES[axis][0]}` : AXIS_FIELDS[axis] ? AXIS_FIELDS[axis][0] : axis));
    state.ignored = [...(state.passes || []), ...fields];
    const v = frameSel.values;
    const curtain = (uboBase.curtain_settings || [1, 0, 150, 0]).slice();
    curtain[0] = v.CURTAIN_MODE;
    this.renderer.upload("shared_config", sharedConfig({ ...uboBase, overlay_mode: v.OVERLAY_MODE,
      overlay_postshading_enabled: v.OVERLAY_POSTSHADING, normal_mode: v.NORMAL_MODE,
      height_lines_enabled: v.HEIGHT_LINES ? 1 : 0, curtain_settings: curtain,
      ssao_enabled: v.SSAO_ENABLED === 1 ? 1 : 0, csm_enabled: v.CSM_ENABLED === 1 ? 1 : 0,   // the passes drawn
      ...(v.SSAO_ENABLED === 1 ? { ssao_kernel: v.SSAO_KERNEL_SIZE || 32 } : {}) }));
    const text = state.ignored.join(", ");
    if (text && text !== this.noted) {
      const lacking = frameSel.dropped.map((axis) => (axis in this.wanted ? `${axis}=${this.wanted[axis]}` : axis));
      console.info("view: URL config fields not drawn here:", text,
                   lacking.length ? `(the manifest lists no variant with ${lacking.join(", ")}: drawn at the default)` : "",
                   (state.passes || []).length ? "(shadow map thumbnails: not in this page)" : "");
    }
    this.noted = text;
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
