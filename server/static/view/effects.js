// effects.js: the AO and shadow passes of /view: which named set a frame draws, the programs and
// axis values it needs, and the passes between the geometry pass and compose (ssao.js, shadows.js,
// cascades.js).
//
// The sets are shaders/programs.toml's [sets.ssao.*] and [sets.shadows.*] (the served manifest
// does not carry them; tests/server/test_view_effects.py checks this copy). A frame's sets, as
// `render --ssao SET --shadows SET --url URL` picks them (cli/render.py, render_url.py):
//   - the fragment's page settings #ssao=original|fixed|horizon and #shadows=raymarch|original|fixed
//     (off: none), as the command line's --ssao / --shadows, and #shadowmap=N (texels per
//     cascade side, default 2048 as render's --shadow-map-size);
//   - then the URL's config, which wins as it does for render --url: ssao_enabled turns SSAO on
//     (the original set where the fragment names none) or off, ssao_kernel gives
//     SSAO_KERNEL_SIZE, csm_enabled turns the cascades on (shadows.original where the fragment
//     names no cascade set) or off; shadows.raymarch replaces the cascades (SHADOW_RAYMARCH's
//     constraint), as render draws it.
// Drawn: every set. Not drawn: the shadow map thumbnails (overlay_shadowmaps_enabled), listed in
// urlState.ignored.
// A variant the manifest lacks: SSAO_KERNEL_SIZE goes back to the set's own value, then the whole
// set is dropped (listed in ignored), before any axis of the scene but FORWARD_SHADING (programs.js
// resolveFrame; the forward variants exclude the passes, so the frame stays deferred).
// Nothing is made for a set that is off: no program slot, no target, no heightmap.

import { SsaoPasses } from "./ssao.js";
import { HeightmapShadows } from "./shadows.js";
import { ShadowCascades } from "./cascades.js";

export const SSAO_SETS = {
  original: { SSAO_ENABLED: 1 },
  fixed: { SSAO_ENABLED: 1, SSAO_BLUR_FIX: 1, SSAO_SAMPLE_GUARD: 1, SSAO_BLUR_SKY: 1 },
  horizon: { SSAO_ENABLED: 1, SSAO_METHOD: 1, SSAO_KERNEL_SIZE: 16, SSAO_RESOLUTION: 2, SSAO_BLUR_FIX: 1, SSAO_BLUR_SKY: 1 },
};
export const SHADOW_SETS = {
  original: { CSM_ENABLED: 1 },
  fixed: { CSM_ENABLED: 1, CSM_FAR_FIX: 1, CSM_HORIZON_FIX: 1, CSM_BIAS_FIX: 1 },
  raymarch: { SHADOW_RAYMARCH: 1 },
};
export const SET_RUNTIME = { "shadows.fixed": { csm_skip_empty: true }, "shadows.raymarch": { heightmap_size: 1024 } };
const CASCADE_SETS = ["original", "fixed"];
const SSAO_KERNELS = [8, 16, 32, 64];         // SSAO_KERNEL_SIZE's values
// the manifest programs of the passes (their variants are kept by hash as the others)
export const EFFECT_PROGRAMS = ["ssao", "ssao_blur", "ssao_upsample", "shadowmap"];

function pickSet(sets, text, what) {
  if (text === null || text === undefined || text === "" || text === "off") return null;
  if (!(text in sets)) throw new Error(`#${what}=${text}: want off or one of ${Object.keys(sets).join(", ")}`);
  return text;
}

// config (urlstate.js decodeConfig, or null) and the page's #ssao / #shadows ->
// {axes (the effect axes wanted), sets ({ssao, shadows}: the set names drawn, or null),
//  ignored (config fields not drawn), shadowMapSize, csmSkipEmpty, heightmapSize (the sets'
//  runtime parameters), ssaoSetKernel (the SSAO set's own SSAO_KERNEL_SIZE)}
export function frameEffects(config, page = {}) {
  let ssao = pickSet(SSAO_SETS, page.ssao, "ssao");
  let shadows = pickSet(SHADOW_SETS, page.shadows, "shadows");
  const ignored = [];
  const axes = {};
  if (config) {
    if (!config.ssao_enabled) ssao = null;
    else if (!ssao) ssao = "original";
  }
  if (ssao) {
    Object.assign(axes, SSAO_SETS[ssao]);
    if (config && config.ssao_kernel !== (SSAO_SETS[ssao].SSAO_KERNEL_SIZE || 32)) {
      if (SSAO_KERNELS.includes(config.ssao_kernel)) axes.SSAO_KERNEL_SIZE = config.ssao_kernel;
      else ignored.push("ssao_kernel");
    }
  }
  let cascades = CASCADE_SETS.includes(shadows) ? shadows : null;
  if (config) cascades = config.csm_enabled ? cascades || "original" : null;
  if (shadows === "raymarch") Object.assign(axes, SHADOW_SETS.raymarch);   // replaces the cascades
  else if (cascades) Object.assign(axes, SHADOW_SETS[cascades]);
  shadows = shadows === "raymarch" ? shadows : cascades;
  if (config && config.overlay_shadowmaps_enabled) ignored.push("overlay_shadowmaps_enabled");
  const mapText = page.shadowmap === null || page.shadowmap === undefined ? "2048" : page.shadowmap;
  const shadowMapSize = Number(mapText);
  if (!(Number.isInteger(shadowMapSize) && shadowMapSize >= 16 && shadowMapSize <= 8192)) {
    throw new Error(`#shadowmap=${mapText}: want texels per cascade side, 16..8192`);
  }
  return { axes, sets: { ssao, shadows }, ignored, shadowMapSize,
           csmSkipEmpty: !!(SET_RUNTIME[`shadows.${shadows}`] || {}).csm_skip_empty,
           heightmapSize: SET_RUNTIME["shadows.raymarch"].heightmap_size, ssaoSetKernel: ssao && (SSAO_SETS[ssao].SSAO_KERNEL_SIZE || 32) };
}

// the frame's effect program slots for its axis values: [{name (renderer.programs key),
// program (the manifest's), axes (pass parameters)}]; none while the effects are off
const cascadesOn = (values) => values.CSM_ENABLED === 1 && values.SHADOW_RAYMARCH !== 1;
export function effectPrograms(values) {
  const out = [];
  if (cascadesOn(values)) out.push({ name: "shadowmap", program: "shadowmap", axes: {} });
  if (values.SSAO_ENABLED !== 1) return out;
  out.push({ name: "ssao", program: "ssao", axes: {} },
    { name: "ssao_blur_0", program: "ssao_blur", axes: { SSAO_BLUR_DIRECTION: 0 } },
    { name: "ssao_blur_1", program: "ssao_blur", axes: { SSAO_BLUR_DIRECTION: 1 } });
  if (values.SSAO_RESOLUTION === 2) out.push({ name: "ssao_upsample", program: "ssao_upsample", axes: {} });
  return out;
}

// a pass's program slot -> the manifest's program (POST /diagnostics names that one)
export const manifestProgram = (slot) => ({ ssao_blur_0: "ssao_blur", ssao_blur_1: "ssao_blur" })[slot] || slot;

// the manifest lacks a variant of `program` (its axes: programAxes): give up the effect part
// first. values is changed in place; returns the field listed in ignored, or null (nothing to give up)
export function dropEffect(values, program, programAxes, effects) {
  // the forward variants exclude the passes (FORWARD_SHADING's constraint): forward goes first
  if (values.FORWARD_SHADING === 1 && "FORWARD_SHADING" in programAxes) return null;
  const ssaoOn = values.SSAO_ENABLED === 1;
  const touches = (names) => names.some((a) => a in programAxes);
  if (ssaoOn && effects.ssaoSetKernel && values.SSAO_KERNEL_SIZE !== effects.ssaoSetKernel && touches(["SSAO_KERNEL_SIZE"])) {
    values.SSAO_KERNEL_SIZE = effects.ssaoSetKernel;
    return "ssao_kernel";
  }
  const ssaoAxes = Object.keys(SSAO_SETS.horizon).concat(Object.keys(SSAO_SETS.fixed));
  if (ssaoOn && (touches(ssaoAxes) || program.startsWith("ssao"))) {
    for (const a of ssaoAxes) delete values[a];
    return "ssao_enabled";
  }
  if (values.SHADOW_RAYMARCH === 1 && touches(["SHADOW_RAYMARCH"])) {
    delete values.SHADOW_RAYMARCH;
    return "shadows=raymarch";
  }
  const csmAxes = Object.keys(SHADOW_SETS.fixed);
  if (values.CSM_ENABLED === 1 && (touches(csmAxes) || program === "shadowmap")) {
    for (const a of csmAxes) delete values[a];
    return "csm_enabled";
  }
  return null;
}

// the passes a frame runs between the geometry pass and compose (render.js draw())
export class FrameEffects {
  constructor(renderer) {
    this.renderer = renderer;
    this.ssao = null;              // SsaoPasses while SSAO is on
    this.shadows = null;           // HeightmapShadows while shadows.raymarch is on
    this.cascades = null;          // ShadowCascades while shadows.original / fixed is on
    this.settings = { ssao: null, heightmapSize: 0, cascades: null };
  }

  // the axis values of the programs installed (programs.js, at the swap), frameEffects' answer and
  // the UBO's sun_light_dir (float32, as the desktop reads it back for the cascades)
  configure(values, wanted, lightDir) {
    const ssao = values.SSAO_ENABLED === 1
      ? { half: values.SSAO_RESOLUTION === 2, kernel: values.SSAO_METHOD === 1 ? 0 : values.SSAO_KERNEL_SIZE || 32 } : null;
    const cascades = cascadesOn(values) ? { cascades: values.SHADOW_CASCADES || 4, mapSize: wanted.shadowMapSize,
                                            skipEmpty: wanted.csmSkipEmpty, lightDir } : null;
    this.settings = { ssao, heightmapSize: values.SHADOW_RAYMARCH === 1 ? wanted.heightmapSize : 0, cascades };
    if (!ssao && this.ssao) { this.ssao.release(); this.ssao = null; }
    if (!this.settings.heightmapSize && this.shadows) { this.shadows.release(); this.shadows = null; }
    if (!cascades && this.cascades) { this.cascades.release(); this.cascades = null; }
  }

  // after the geometry pass: {sampler: texture} for compose (whose uniforms are set here)
  draw(camera, tiles) {
    const r = this.renderer, [w, h] = r.size, out = {};
    if (this.settings.cascades) {
      this.cascades = this.cascades || new ShadowCascades(r);
      Object.assign(out, this.cascades.draw(camera, tiles, this.settings.cascades));
      r.mark("shadows", null);      // profiling (render.js mark; the maps have no colour to read)
    }
    if (this.settings.ssao) {
      this.ssao = this.ssao || new SsaoPasses(r);
      out.texin_ssao = this.ssao.draw(this.settings.ssao, w, h);
      r.mark("ssao", this.ssao.full[0].fbo);
    }
    if (this.settings.heightmapSize) {
      this.shadows = this.shadows || new HeightmapShadows(r);
      const tex = this.shadows.update(tiles, camera.position, this.settings.heightmapSize);
      if (tex) out.texin_heightmap = tex;
      const compose = r.programs.compose;
      r.gl.useProgram(compose.program);
      this.shadows.setUniforms(compose);
      r.mark("shadows", null);                      // the heightmap: CPU resampling + upload
    }
    return out;
  }

  summary() {                      // for tests and tools: what exists now
    return { settings: this.settings, ssao: this.ssao && this.ssao.summary(),
             heightmap: this.shadows && this.shadows.summary(), cascades: this.cascades && this.cascades.summary() };
  }
}
