// render.js: the WebGL2 deferred frame (renderer/gpu/pipeline.py, deferred path, no SSAO/shadows):
//
//   UBOs at binding points 0/1/2 (shared_config, camera_config, shadow_config; std140 as in
//   renderer/scene/ubo_blocks.py) -> atmosphere_bg into the 1 x H sky target -> the tiles into
//   the G-buffer (RGBA8 albedo, RGBA32F position, RG16UI normal, R32UI distance code, depth)
//   -> [effects.js: shadow cascades, SSAO passes, the ray-marched shadows' heightmap]
//   -> compose onto the canvas.
// The forward frame (`forward` set: the tile and compose programs are FORWARD_SHADING 1
// variants, pipeline.py _finish_forward): the sky target -> compose's sky-only variant into an
// RGBA8 target with the G-buffer's depth -> the tiles front to back, shaded as drawn (they read
// the sky at texin_atmosphere, unit 3) -> blitted onto the canvas (the canvas has no depth).
// Stages (`profile` set: each stage ends in a 1-pixel read-back of its target, so it is timed
// done; pipeline.py's names): atmosphere, geometry, compose (deferred); atmosphere, background,
// geometry, present (forward).
//
// Texture units as the desktop renderer: tile pass height_texture 0 (R16UI, NEAREST; RG16UI with
// G = 1 over no data for a tile that has any: passes_geometry.with_nodata_channel, tiles.js),
// ortho_texture 1 (RGBA8: the tile's ortho photo where the server has one, setOrtho: mipmapped,
// LINEAR_MIPMAP_LINEAR / LINEAR as passes_geometry.TileTextures; else the 65 x 65 hypsometric
// tint of its heights, LINEAR, tiles.js), v = 0 the north edge; compose texin_albedo 0, texin_position 1,
// texin_normal 2, texin_atmosphere 3 (G-buffer NEAREST, sky LINEAR); where their sets are on
// (effects.js) texin_ssao 4, shadow_map_0..3 6..9, texin_heightmap 11.
// WebGL2 differences: the albedo target is RGBA8 (RGB8 is not colour-renderable in ES 3.0) and
// the RGBA32F target needs EXT_color_buffer_float (without it: an error, see server/README.md).
// Beside it: buffers.js (the std140 blocks' bytes, the tile index strip), tiletextures.js (the
// tiles' textures behind addTile / setApron / setOrtho), readback.js (readSky, meanColour,
// terrainShare for tests and tools).

import { cameraConfig, shadowConfig, sharedConfig, tileIndices } from "./buffers.js";
import { groundHeight, tileBounds } from "./tiles.js";
import { FrameEffects } from "./effects.js";
import * as readBack from "./readback.js";
import * as tileTextures from "./tiletextures.js";

// main.js, programs.js and pageurl.js import the block builders from here
export { cameraConfig, shadowConfig, sharedConfig, tileIndices };

export const UNIT = { texin_albedo: 0, texin_position: 1, texin_normal: 2, texin_atmosphere: 3,
  texin_ssao: 4, texin_heightmap: 11,        // from here effects.js's inputs, at pipeline.py's units
  shadow_map_0: 6, shadow_map_1: 7, shadow_map_2: 8, shadow_map_3: 9 };
const UNIT_HEIGHT = 0, UNIT_ORTHO = 1;
const BLOCKS = { shared_config: 0, camera_config: 1, shadow_config: 2 };

export class GLError extends Error {}

export class Renderer {
  constructor(canvas) {
    const gl = canvas.getContext("webgl2", { antialias: false, depth: false, preserveDrawingBuffer: true });
    if (!gl) throw new GLError("WebGL2 is not available in this browser");
    if (!gl.getExtension("EXT_color_buffer_float")) {
      throw new GLError("this browser's WebGL2 lacks EXT_color_buffer_float: the G-buffer's RGBA32F " +
                        "position target cannot be rendered, so the deferred frame cannot be drawn");
    }
    this.gl = gl;
    this.canvas = canvas;
    this.programs = {};
    this.tiles = new Map();        // key -> { heights, ortho, nodata (RG16UI heights), albedo: tint | ortho }
    this.ubos = {};
    for (const [name, binding] of Object.entries(BLOCKS)) {
      const buffer = gl.createBuffer();
      gl.bindBuffer(gl.UNIFORM_BUFFER, buffer);
      gl.bufferData(gl.UNIFORM_BUFFER, { shared_config: 160, camera_config: 416, shadow_config: 352 }[name],
                    gl.DYNAMIC_DRAW);
      gl.bindBufferBase(gl.UNIFORM_BUFFER, binding, buffer);
      this.ubos[name] = buffer;
    }
    this.upload("shared_config", sharedConfig());
    this.upload("shadow_config", shadowConfig());
    this.vao = gl.createVertexArray();          // no attributes: gl_VertexID builds everything
    gl.bindVertexArray(this.vao);
    this.indices = tileIndices();
    this.indexBuffer = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.indexBuffer);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, this.indices, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    this.screenVao = gl.createVertexArray();
    this.forward = false;          // draw the forward frame (programs.js: the variants drawn say so)
    this.profile = null;           // {stage: ms} of the last frame while set (an object), else off
    this.effects = new FrameEffects(this);   // SSAO / shadow passes (programs.js configures them)
    this.size = null;
    this.decodeFbo = gl.createFramebuffer();
  }

  upload(name, data) {
    const gl = this.gl;
    gl.bindBuffer(gl.UNIFORM_BUFFER, this.ubos[name]);
    gl.bufferSubData(gl.UNIFORM_BUFFER, 0, data);
  }

  // -- programs ---------------------------------------------------------------------------------
  // sources: {vertex, fragment} -> {ok, logs: {stage: text}, link, program (null unless ok)};
  // installs nothing: install() swaps it in (all of a revision's programs between two frames)
  compileProgram(sources) {
    const gl = this.gl, logs = {}, shaders = [];
    let ok = true;
    for (const [stage, type] of [["vertex", gl.VERTEX_SHADER], ["fragment", gl.FRAGMENT_SHADER]]) {
      const shader = gl.createShader(type);
      gl.shaderSource(shader, sources[stage]);
      gl.compileShader(shader);
      if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) ok = false;
      const log = gl.getShaderInfoLog(shader) || "";
      if (log.trim()) logs[stage] = log;
      shaders.push(shader);
    }
    let link = "";
    let program = null;
    if (ok) {
      program = gl.createProgram();
      shaders.forEach((s) => gl.attachShader(program, s));
      gl.linkProgram(program);
      if (!gl.getProgramParameter(program, gl.LINK_STATUS)) {
        ok = false;
        link = gl.getProgramInfoLog(program) || "link failed";
        gl.deleteProgram(program);
        program = null;
      }
    }
    shaders.forEach((s) => gl.deleteShader(s));
    return { ok, logs, link, program };
  }

  // a linked program from compileProgram becomes `name`; the one it replaces is deleted
  install(name, program) {
    const gl = this.gl;
    for (const [block, binding] of Object.entries(BLOCKS)) {
      const index = gl.getUniformBlockIndex(program, block);
      if (index !== gl.INVALID_INDEX) gl.uniformBlockBinding(program, index, binding);
    }
    const old = this.programs[name];
    if (old && old.program !== program) gl.deleteProgram(old.program);
    const loc = (u) => gl.getUniformLocation(program, u);
    this.programs[name] = { program, loc };
    gl.useProgram(program);
    if (name === "tile") {
      gl.uniform1i(loc("height_texture"), UNIT_HEIGHT);
      gl.uniform1i(loc("ortho_texture"), UNIT_ORTHO);
      const sky = loc("texin_atmosphere");           // the forward variant's sky
      if (sky) gl.uniform1i(sky, UNIT.texin_atmosphere);
    } else if (name === "compose") {
      for (const [sampler, unit] of Object.entries(UNIT)) gl.uniform1i(loc(sampler), unit);
      gl.uniform1i(loc("shadow_readout"), 0);
    }
    gl.useProgram(null);
  }

  // compile and install at once (keeps the last good one on failure)
  setProgram(name, sources) {
    const result = this.compileProgram(sources);
    if (result.ok) this.install(name, result.program);
    return result;
  }

  // the driver as WebGL tells it (WEBGL_debug_renderer_info where the browser has it)
  driver() {
    const gl = this.gl, info = gl.getExtension("WEBGL_debug_renderer_info");
    return { vendor: String(info ? gl.getParameter(info.UNMASKED_VENDOR_WEBGL) : gl.getParameter(gl.VENDOR)),
             renderer: String(info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER)),
             unmasked: !!info };
  }

  // -- targets ----------------------------------------------------------------------------------
  texture(internal, w, h, format, type, filter) {
    const gl = this.gl, tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texStorage2D(gl.TEXTURE_2D, 1, internal, w, h);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, filter);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    return tex;
  }

  ensureTargets(w, h) {
    if (this.size && this.size[0] === w && this.size[1] === h) return;
    const gl = this.gl;
    if (this.size) {
      Object.values(this.g).forEach((t) => gl.deleteTexture(t));
      gl.deleteRenderbuffer(this.depth);
      gl.deleteFramebuffer(this.gFbo);
      gl.deleteTexture(this.sky);
      gl.deleteFramebuffer(this.skyFbo);
      if (this.forwardFbo) {
        gl.deleteTexture(this.forwardColour);
        gl.deleteFramebuffer(this.forwardFbo);
        this.forwardFbo = null;
      }
    }
    this.size = [w, h];
    this.g = {
      albedo: this.texture(gl.RGBA8, w, h, gl.RGBA, gl.UNSIGNED_BYTE, gl.NEAREST),
      position: this.texture(gl.RGBA32F, w, h, gl.RGBA, gl.FLOAT, gl.NEAREST),
      normal: this.texture(gl.RG16UI, w, h, gl.RG_INTEGER, gl.UNSIGNED_SHORT, gl.NEAREST),
      distance: this.texture(gl.R32UI, w, h, gl.RED_INTEGER, gl.UNSIGNED_INT, gl.NEAREST),
    };
    this.depth = gl.createRenderbuffer();
    gl.bindRenderbuffer(gl.RENDERBUFFER, this.depth);
    gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT32F, w, h);
    this.gFbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.gFbo);
    ["albedo", "position", "normal", "distance"].forEach((name, i) =>
      gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + i, gl.TEXTURE_2D, this.g[name], 0));
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, this.depth);
    gl.drawBuffers([0, 1, 2, 3].map((i) => gl.COLOR_ATTACHMENT0 + i));
    const status = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
    if (status !== gl.FRAMEBUFFER_COMPLETE) throw new GLError(`the G-buffer is incomplete (status 0x${status.toString(16)})`);
    this.sky = this.texture(gl.RGBA8, 1, h, gl.RGBA, gl.UNSIGNED_BYTE, gl.LINEAR);
    this.skyFbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.skyFbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, this.sky, 0);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  // -- tiles (tiletextures.js: their textures in this.tiles) -------------------------------------
  readBitmap(bitmap) { return tileTextures.readBitmap(this, bitmap); }
  addTile(key, decoded) { tileTextures.addTile(this, key, decoded); }
  setApron(key, texels, flags) { return tileTextures.setApron(this, key, texels, flags); }
  setOrtho(key, bitmap) { return tileTextures.setOrtho(this, key, bitmap); }
  albedoKinds() { return tileTextures.albedoKinds(this); }
  dropTile(key) { tileTextures.dropTile(this, key); }

  // waits until the GPU has drawn everything issued so far: WebGL's finish() alone returns
  // before the work is done in Chromium (measured: 0.1 ms for a 265 ms SwiftShader frame), a
  // read-back of one canvas pixel waits for the draws it depends on
  sync() {
    const gl = this.gl;
    gl.finish();
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.syncPixel || (this.syncPixel = new Uint8Array(4)));
  }

  // -- read-back for tests and tools (readback.js) ------------------------------------------------
  readSky() { return readBack.readSky(this); }
  meanColour() { return readBack.meanColour(this); }
  terrainShare() { return readBack.terrainShare(this); }

  // the forward frame's target: RGBA8 with the G-buffer's depth, made on first use per size
  forwardTarget() {
    const gl = this.gl, [w, h] = this.size;
    if (this.forwardFbo) return this.forwardFbo;
    this.forwardColour = this.texture(gl.RGBA8, w, h, gl.RGBA, gl.UNSIGNED_BYTE, gl.NEAREST);
    this.forwardFbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.forwardFbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, this.forwardColour, 0);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, this.depth);
    const status = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
    if (status !== gl.FRAMEBUFFER_COMPLETE) throw new GLError(`the forward target is incomplete (status 0x${status.toString(16)})`);
    return this.forwardFbo;
  }

  // profiling: the stage that just issued its draws into `fbo` is done when one of its pixels
  // reads back (attachment 0); its time is from the previous mark
  mark(stage, fbo) {
    if (!this.profile) return;
    const gl = this.gl;
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, fbo);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.syncPixel || (this.syncPixel = new Uint8Array(4)));
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
    const now = performance.now();
    this.profile[stage] = now - this.profileStart;
    this.profileStart = now;
  }

  // the tiles, front to back, with the installed tile program (G-buffer or shaded: its variant)
  drawTiles(camera, tiles) {
    const gl = this.gl, tile = this.programs.tile;
    gl.useProgram(tile.program);
    gl.bindVertexArray(this.vao);
    const boundsLoc = tile.loc("tile_bounds"), idLoc = tile.loc("tile_id");
    const [cx, cy] = camera.position;
    let drawn = 0;
    for (const t of tiles) {
      const item = this.tiles.get(t.key);
      if (!item) continue;
      gl.activeTexture(gl.TEXTURE0 + UNIT_HEIGHT);
      gl.bindTexture(gl.TEXTURE_2D, item.heights);
      gl.activeTexture(gl.TEXTURE0 + UNIT_ORTHO);
      gl.bindTexture(gl.TEXTURE_2D, item.ortho);
      const b = tileBounds(t);                       // minus the camera in float64 first
      gl.uniform4f(boundsLoc, b[0] - cx, b[1] - cy, b[2] - cx, b[3] - cy);
      if (idLoc) gl.uniform3ui(idLoc, t.x, t.y, t.z);
      gl.drawElements(gl.TRIANGLE_STRIP, this.indices.length, gl.UNSIGNED_SHORT, 0);
      drawn++;
    }
    return drawn;
  }

  // the forward frame after the sky: background, shaded tiles, onto the canvas
  drawForward(camera, tiles) {
    const gl = this.gl, [w, h] = camera.viewport, fbo = this.forwardTarget();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.viewport(0, 0, w, h);
    gl.depthMask(true);
    gl.clearBufferfv(gl.COLOR, 0, [0, 0, 0, 1]);
    gl.clearBufferfv(gl.DEPTH, 0, [1]);
    gl.activeTexture(gl.TEXTURE0 + UNIT.texin_atmosphere);
    gl.bindTexture(gl.TEXTURE_2D, this.sky);
    this.screen("compose");                          // its sky-only variant
    this.mark("background", fbo);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    const drawn = this.drawTiles(camera, tiles);
    gl.disable(gl.DEPTH_TEST);
    this.mark("geometry", fbo);
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, fbo);
    gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
    gl.blitFramebuffer(0, 0, w, h, 0, 0, w, h, gl.COLOR_BUFFER_BIT, gl.NEAREST);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    this.mark("present", null);
    gl.bindVertexArray(null);
    gl.activeTexture(gl.TEXTURE0 + UNIT.texin_atmosphere);
    gl.bindTexture(gl.TEXTURE_2D, null);
    gl.activeTexture(gl.TEXTURE0);
    return drawn;
  }

  // -- the frame --------------------------------------------------------------------------------
  screen(name) {
    const gl = this.gl;
    gl.useProgram(this.programs[name].program);
    gl.bindVertexArray(this.screenVao);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  // tiles: [{z, x, y, key}] front to back, all loaded; returns the number drawn
  draw(camera, tiles) {
    const gl = this.gl, [w, h] = camera.viewport;
    this.ensureTargets(w, h);
    if (this.profile) { this.profile = {}; this.profileStart = performance.now(); }
    this.upload("camera_config", cameraConfig(camera.cameraConfig()));
    gl.disable(gl.BLEND);
    gl.disable(gl.CULL_FACE);

    gl.disable(gl.DEPTH_TEST);                     // the sky: 1 x H
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.skyFbo);
    gl.viewport(0, 0, 1, h);
    const sky = this.programs.atmosphere_bg, groundLoc = sky.loc("ground_height");
    if (groundLoc) {                               // the plane beyond the data at the cut's height
      gl.useProgram(sky.program);
      const samples = tiles.map((t) => this.tiles.get(t.key)).filter(Boolean).map((item) => item.ground);
      this.groundHeight = groundHeight(samples, camera.position[2]);
      gl.uniform1f(groundLoc, this.groundHeight);
    }
    this.screen("atmosphere_bg");
    this.mark("atmosphere", this.skyFbo);
    if (this.forward) return this.drawForward(camera, tiles);

    gl.bindFramebuffer(gl.FRAMEBUFFER, this.gFbo);   // the geometry pass
    gl.viewport(0, 0, w, h);
    gl.depthMask(true);
    gl.clearBufferfv(gl.COLOR, 0, [0, 0, 0, 0]);
    gl.clearBufferfv(gl.COLOR, 1, [0, 0, 0, -1]);    // w < 0: sky
    gl.clearBufferuiv(gl.COLOR, 2, [0, 0, 0, 0]);
    gl.clearBufferuiv(gl.COLOR, 3, [0, 0, 0, 0]);
    gl.clearBufferfv(gl.DEPTH, 0, [1]);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    const drawn = this.drawTiles(camera, tiles);
    gl.disable(gl.DEPTH_TEST);
    this.mark("geometry", this.gFbo);
    const effectInputs = this.effects.draw(camera, tiles);   // {texin_ssao, ...} of the passes on

    gl.bindFramebuffer(gl.FRAMEBUFFER, null);       // compose onto the canvas
    gl.viewport(0, 0, w, h);
    const inputs = { texin_albedo: this.g.albedo, texin_position: this.g.position,
                     texin_normal: this.g.normal, texin_atmosphere: this.sky, ...effectInputs };
    for (const [name, tex] of Object.entries(inputs)) {
      gl.activeTexture(gl.TEXTURE0 + UNIT[name]);
      gl.bindTexture(gl.TEXTURE_2D, tex);
    }
    this.screen("compose");
    this.mark("compose", null);
    gl.bindVertexArray(null);
    for (const unit of Object.values(UNIT)) {       // leave no G-buffer texture bound as input
      gl.activeTexture(gl.TEXTURE0 + unit);
      gl.bindTexture(gl.TEXTURE_2D, null);
    }
    gl.activeTexture(gl.TEXTURE0);
    return drawn;
  }
}
