// readback.js: read-backs of the Renderer's last frame for tests and tools (main.js exposes
// them as window.shaderkitView.readSky / meanColour / terrainShare). Each takes the Renderer (`r`).

// the sky target: H rows of [r, g, b], row 0 at the bottom (GL order)
export function readSky(r) {
  const gl = r.gl, h = r.size[1], px = new Uint8Array(4 * h);
  gl.bindFramebuffer(gl.FRAMEBUFFER, r.skyFbo);
  gl.readPixels(0, 0, 1, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return Array.from({ length: h }, (_, i) => [px[4 * i], px[4 * i + 1], px[4 * i + 2]]);
}

// the mean [r, g, b] of the canvas as last drawn (preserveDrawingBuffer)
export function meanColour(r) {
  const gl = r.gl, [w, h] = r.size, px = new Uint8Array(4 * w * h);
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
  const sum = [0, 0, 0];
  for (let i = 0; i < px.length; i += 4) { sum[0] += px[i]; sum[1] += px[i + 1]; sum[2] += px[i + 2]; }
  return sum.map((v) => v / (w * h));
}

// share of G-buffer pixels holding terrain (position.w > 0)
export function terrainShare(r) {
  const gl = r.gl, [w, h] = r.size, px = new Float32Array(4 * w * h);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, r.gFbo);
  gl.readBuffer(gl.COLOR_ATTACHMENT1);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, px);
  gl.readBuffer(gl.COLOR_ATTACHMENT0);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
  let terrain = 0;
  for (let i = 3; i < px.length; i += 4) if (px[i] > 0) terrain++;
  return terrain / (w * h);
}
