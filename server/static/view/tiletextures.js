// tiletextures.js: the tiles' GL side, kept in the Renderer's `tiles` map (key -> { heights,
// ortho, nodata, albedo: "tint" | "ortho", raw, apron, ground }) and drawn by render.js: height
// PNGs decoded to their exact bytes, the height texture (R16UI, or RG16UI with G = 1 over no
// data; (N + 2)^2 once its apron is made), the albedo (the 65 x 65 tint, then the ortho photo).
// Each function takes the Renderer (`r`); its methods of the same names call them.

import { APRON_SIZE, TILE_SIZE, groundSamples } from "./tiles.js";

// an ImageBitmap of a height PNG -> its exact bytes (no colour conversion, no premultiply)
export function readBitmap(r, bitmap) {
  const gl = r.gl, w = bitmap.width, h = bitmap.height;
  const tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
  gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
  gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, w, h, 0, gl.RGBA, gl.UNSIGNED_BYTE, bitmap);
  gl.bindFramebuffer(gl.FRAMEBUFFER, r.decodeFbo);
  gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
  const rgba = new Uint8Array(w * h * 4);
  gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, rgba);   // row 0 = the image's top row
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  gl.deleteTexture(tex);
  return rgba;
}

// the height texture of n x n raw heights (n: 65, or 67 with the apron) and no-data flags (or null)
export function heightTexture(r, raw, flags, n) {
  const gl = r.gl;
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
  let heights;
  if (flags) {             // RG16UI, G = 1 over no data: tile_geometry.glsl's cut (ES: a discard)
    const rg = new Uint16Array(n * n * 2);
    for (let i = 0; i < n * n; i++) { rg[2 * i] = raw[i]; rg[2 * i + 1] = flags[i]; }
    heights = r.texture(gl.RG16UI, n, n, gl.RG_INTEGER, gl.UNSIGNED_SHORT, gl.NEAREST);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, n, n, gl.RG_INTEGER, gl.UNSIGNED_SHORT, rg);
  } else {                 // all valid: R16UI (G reads 0 = valid)
    heights = r.texture(gl.R16UI, n, n, gl.RED_INTEGER, gl.UNSIGNED_SHORT, gl.NEAREST);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, n, n, gl.RED_INTEGER, gl.UNSIGNED_SHORT, raw);
  }
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
  return heights;
}

export function addTile(r, key, decoded) {
  const gl = r.gl, n = TILE_SIZE;
  const heights = heightTexture(r, decoded.raw, decoded.nodata, n);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
  const ortho = r.texture(gl.RGBA8, n, n, gl.RGBA, gl.UNSIGNED_BYTE, gl.LINEAR);
  gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, n, n, gl.RGBA, gl.UNSIGNED_BYTE, decoded.albedo);
  gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
  const [z, x, y] = key.split("/").map(Number);
  // raw: the heights again on the CPU, for the ray-marched shadows' heightmap (shadows.js);
  // ground: the samples the plane beyond the data is placed by (tiles.js groundHeight)
  r.tiles.set(key, { heights, ortho, nodata: !!decoded.nodata, albedo: "tint", raw: decoded.raw,
                     apron: false, ground: groundSamples({ z, x, y }, decoded) });
}

// the tile's height texture becomes (N + 2)^2 with its neighbours' ring (apron.js); false when
// the tile is not loaded (any more)
export function setApron(r, key, texels, flags) {
  const item = r.tiles.get(key);
  if (!item) return false;
  const heights = heightTexture(r, texels, flags, APRON_SIZE);
  r.gl.deleteTexture(item.heights);
  item.heights = heights;
  item.apron = true;
  return true;
}

// an ImageBitmap of the tile's ortho photo (row 0 = north, as the tint) becomes its albedo:
// RGBA8 with a full mip chain (the desktop's build_mipmaps, LINEAR_MIPMAP_LINEAR / LINEAR,
// clamped); the tint texture it replaces is deleted. False when the tile is not loaded (any more).
export function setOrtho(r, key, bitmap) {
  const gl = r.gl, item = r.tiles.get(key);
  if (!item) return false;
  const w = bitmap.width, h = bitmap.height;
  const levels = Math.floor(Math.log2(Math.max(w, h))) + 1;
  const tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.texStorage2D(gl.TEXTURE_2D, levels, gl.RGBA8, w, h);
  gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);   // the JPEG's bytes, as PIL reads them
  gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
  gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
  gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, bitmap);
  gl.generateMipmap(gl.TEXTURE_2D);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR_MIPMAP_LINEAR);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  gl.bindTexture(gl.TEXTURE_2D, null);
  gl.deleteTexture(item.ortho);
  item.ortho = tex;
  item.albedo = "ortho";
  return true;
}

export function albedoKinds(r) {               // {tint: n, ortho: n} over the loaded tiles
  const out = { tint: 0, ortho: 0 };
  for (const item of r.tiles.values()) out[item.albedo]++;
  return out;
}

export function dropTile(r, key) {
  const item = r.tiles.get(key);
  if (!item) return;
  r.gl.deleteTexture(item.heights);
  r.gl.deleteTexture(item.ortho);
  r.tiles.delete(key);
}
