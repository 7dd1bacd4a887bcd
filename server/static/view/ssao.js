// ssao.js: the SSAO passes of a frame, as the desktop renderer's (renderer/gpu/ssao.py):
//
//   full:  ssao -> blur 0 -> blur 1                              (full-size R8 ping-pong)
//   half:  ssao -> blur 0 -> blur 1 (half-size R8) -> upsample   (into the full-size target)
//
// and the full-size target becomes compose's texin_ssao. Targets are R8, LINEAR, clamped
// (gbuffer.py ColorTarget), made on the first SSAO frame and dropped when SSAO goes off; the
// half-size pair is floor(w / 2) x floor(h / 2) (ensure_ssao_low). Inputs at the desktop's units:
// texin_position 1, texin_normal 2, texin_ssao 4, texin_noise 5 (pipeline.py UNIT).
//
// The kernel and the noise are the desktop's (renderer/gpu/shadows.py ssao_kernel, ssao_noise),
// so pictures compare: numpy's seeded generator is not reproduced here, its draws are tabled.
// KERNEL_DIRECTIONS holds the 64 unscaled samples (float64, seed 1; a kernel of N takes the first
// N, each scaled by 0.1 + 0.9 (i / N)^2 and rounded to float32 as numpy does), NOISE the 16
// (cos, sin) rotations (float32, seed 2; z = 0), row 0 first as ssao_noise().tobytes() uploads
// them. tests/server/test_view_effects.py checks both against the Python.

const UNITS = { texin_position: 1, texin_normal: 2, texin_ssao: 4, texin_noise: 5 };

const KERNEL_DIRECTIONS = [
  0.024574659576012587, 0.936418831526751, 0.14983868533391526, -0.16700976245780397, -0.06805192302700878, 0.367315407002458,
  0.044018312976984005, -0.4193285837803789, 0.3344011849710228, -0.2100284942305558, 0.3557811532975037, 0.1869976960632104,
  -0.24488942980884296, -0.06483417735399459, 0.06807338090981074, 0.595955672010375, -0.5227041212615309, 0.5774622876767345,
  0.2202343330193708, 0.10723641558107584, 0.12909658636281154, -0.06196976783747873, 0.08581506156209273, 0.047120730432474695,
  0.26283360164404285, 0.588887872845397, 0.6523531637672206, -0.055707164400070605, 0.003459170607448106, 0.02778877459296604,
  0.076281034114921, 0.19033146573672063, 0.16001818429255893, 0.6018204032513627, 0.01681413931878286, 0.452309607084927,
  -0.47328319532520685, 0.42966038863962575, 0.4592565327371292, -0.05685396861766705, 0.05574419219906997, 0.017636345634342538,
  0.25023188632048005, 0.2544982709334935, 0.30872871001195956, -0.25775944397419803, -0.5622962164778804, 0.36831040501272766,
  0.5176574238251365, -0.3364806913554317, 0.16600045012451473, 0.26263320132086404, 0.39919172707100603, 0.06479624938937102,
  0.019386074311531085, -0.003795681725696933, 0.014476401732092534, 0.25028683928053097, 0.6047067579036698, 0.5965168713311043,
  0.06956036504894743, -0.11037657183056786, 0.16668702607924976, 0.07938114607516537, -0.10478294404590185, 0.09890302830372602,
  -0.054288288028800445, -0.07968547747731179, 0.15030276822746003, -0.08375228931712692, -0.39894727598655905, 0.10595585046913626,
  -0.6248928406305919, 0.21115245145854708, 0.30162041804528844, 0.2090537889328799, -0.09344044630444895, 0.5892030236719618,
  0.1378564184986379, -0.07029138115074499, 0.12077746776780755, 0.06334765640458662, -0.032786430276520104, 0.01639850951654334,
  -0.0623709514274757, 0.06776130582072595, 0.08986136778127117, -0.15523735909738445, -0.09919041060703468, 0.4170537664692955,
  0.06256042021697955, 0.24562208173381464, 0.2626524113748602, -0.06889168449239753, -0.17662301644214445, 0.0732486935972724,
  -0.38333559637308473, -0.3295616673546749, 0.27753466574453967, 0.5312885476029057, 0.3093682648873461, 0.44554731710359347,
  0.08819403890042056, 0.3798209008335623, 0.3135513555578312, -0.12863990610698028, -0.0035134392417395907, 0.03236877637643089,
  0.014523175367735057, 0.6826705005868817, 0.3532139349452843, 0.017237476617428794, -0.2360374187490623, 0.3245009440503536,
  -0.3684538457727562, 0.624386098127184, 0.11197646439812778, -0.7504513064377399, -0.2584435672679105, 0.27873696362877476,
  -0.13170397151808136, 0.5687393575460702, 0.3745694113055085, 0.07343286221533472, -0.651704172907002, 0.6747195204478874,
  -0.15657745034164217, 0.2558396574095064, 0.19868619533348536, 0.26836831697484165, -0.22570824540907924, 0.3617342215261882,
  -0.20131953104850323, -0.002677905341916368, 0.20237013635166906, 0.8157337662523108, -0.18801634800270722, 0.3438865055028607,
  -0.17538296580554735, -0.07132270948802487, 0.1813141725547479, 0.40477826882514606, 0.12255812447357042, 0.46736980223345953,
  -0.20794621961035223, 0.39496577215105577, 0.020055483453087813, -0.1966728988964588, -0.035185973989208245, 0.09793377082154296,
  0.09024540693749342, -0.16322421089142447, 0.5756769191030515, 0.198121737956654, 0.12742866935309904, 0.16502256149538674,
  0.7193804009188527, -0.6328085062567005, 0.09567355749447684, 0.06390151984332561, 0.43743400998930426, 0.4226083875978565,
  -0.40596024952274495, -0.2727895346570106, 0.293813046044144, -0.3047618465336508, 0.4034655313058179, 0.06888532963829515,
  -0.10867409751977339, 0.06635636779984751, 0.04217459261979085, -0.4302582959941265, -0.30815144732837185, 0.09088178297830574,
  -0.058853503514356593, 0.5496887947537991, 0.5734668256739759, 0.00639059493323074, 0.012850010048347908, 0.01748139577272599,
  -0.5593275360058003, -0.20465914337558866, 0.06853419794715573, -0.06402920857107597, -0.06296697756552001, 0.03851973420436224,
  0.01973818001141373, 0.01234309193768963, 0.02484258448486279, -0.12768726556094187, 0.3352640985965162, 0.14151296601987604,
];

const NOISE = [
  -0.07289647310972214, 0.9973394870758057, -0.2999868094921112, 0.9539433717727661, 0.39267849922180176, -0.9196758270263672, 0.8378164768218994, 0.5459519028663635,
  -0.8086455464363098, -0.588296115398407, -0.13430114090442657, -0.9909405708312988, 0.38035401701927185, 0.9248409867286682, 0.9405682682991028, 0.33960458636283875,
  -0.15624436736106873, 0.987718403339386, -0.549374520778656, -0.8355762362480164, -0.9244419932365417, -0.3813227117061615, 0.587468683719635, 0.8092468976974487,
  -0.9117411375045776, 0.41076523065567017, -0.4856180250644684, -0.8741710782051086, -0.8846011757850647, 0.4663483202457428, -0.6698257327079773, -0.7425183653831482,
];

// the desktop's ssao_kernel(size): size x 3 float32
export function ssaoKernel(size) {
  if (!(size >= 1 && size <= 64)) throw new Error(`SSAO kernel size ${size}: want 1..64`);
  const out = new Float32Array(size * 3);
  for (let i = 0; i < size; i++) {
    const t = (i / size) * (i / size);
    for (let k = 0; k < 3; k++) out[i * 3 + k] = KERNEL_DIRECTIONS[i * 3 + k] * (0.1 + 0.9 * t);
  }
  return out;
}

// the desktop's ssao_noise(): 4 x 4 x 3 float32, row 0 first
export function ssaoNoise() {
  const out = new Float32Array(48);
  for (let i = 0; i < 16; i++) { out[i * 3] = NOISE[i * 2]; out[i * 3 + 1] = NOISE[i * 2 + 1]; }
  return out;
}

export class SsaoPasses {
  constructor(renderer) {
    this.renderer = renderer;
    this.full = null;       // [target, target] at the canvas size: {texture, fbo, w, h}
    this.low = null;        // the half-size pair (SSAO_RESOLUTION 2)
    this.noise = null;
    this.kernels = new Map();   // size -> Float32Array
  }

  target(w, h) {
    const r = this.renderer, gl = r.gl;
    const texture = r.texture(gl.R8, w, h, gl.RED, gl.UNSIGNED_BYTE, gl.LINEAR);
    const fbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, texture, 0);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return { texture, fbo, w, h };
  }

  ensure(w, h, half) {
    if (this.full && (this.full[0].w !== w || this.full[0].h !== h)) this.release();
    if (!this.full) this.full = [this.target(w, h), this.target(w, h)];
    if (half && !this.low) {
      const lw = Math.max(1, Math.floor(w / 2)), lh = Math.max(1, Math.floor(h / 2));
      this.low = [this.target(lw, lh), this.target(lw, lh)];
    } else if (!half && this.low) {
      this.low.forEach((t) => this.drop(t));
      this.low = null;
    }
    if (!this.noise) {          // RGB32F 4 x 4, NEAREST, REPEAT (tiled over the target)
      const gl = this.renderer.gl;
      this.noise = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D, this.noise);
      gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RGB32F, 4, 4);
      gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
      gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, 4, 4, gl.RGB, gl.FLOAT, ssaoNoise());
      for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, p, gl.NEAREST);
      for (const p of [gl.TEXTURE_WRAP_S, gl.TEXTURE_WRAP_T]) gl.texParameteri(gl.TEXTURE_2D, p, gl.REPEAT);
    }
  }

  // one screen pass of program `name` into target, reading inputs {sampler: texture}
  pass(name, target, inputs, kernelSize = 0) {
    const r = this.renderer, gl = r.gl, prog = r.programs[name];
    gl.bindFramebuffer(gl.FRAMEBUFFER, target.fbo);
    gl.viewport(0, 0, target.w, target.h);
    gl.useProgram(prog.program);
    for (const [sampler, tex] of Object.entries(inputs)) {
      gl.activeTexture(gl.TEXTURE0 + UNITS[sampler]);
      gl.bindTexture(gl.TEXTURE_2D, tex);
      gl.uniform1i(prog.loc(sampler), UNITS[sampler]);
    }
    const samples = kernelSize ? prog.loc("samples") : null;
    if (samples) {
      if (!this.kernels.has(kernelSize)) this.kernels.set(kernelSize, ssaoKernel(kernelSize));
      gl.uniform3fv(samples, this.kernels.get(kernelSize));
    }
    r.screen(name);
  }

  // the passes for a frame drawn into r.g (G-buffer) at w x h; returns compose's texin_ssao.
  // settings: {half, kernel}. A program not (yet) compiled: AO 1 (unoccluded), nothing drawn.
  draw(settings, w, h) {
    const r = this.renderer, gl = r.gl;
    this.ensure(w, h, settings.half);
    const names = ["ssao", "ssao_blur_0", "ssao_blur_1", ...(settings.half ? ["ssao_upsample"] : [])];
    const out = this.full[0];
    if (!names.every((n) => r.programs[n])) {
      gl.bindFramebuffer(gl.FRAMEBUFFER, out.fbo);
      gl.clearBufferfv(gl.COLOR, 0, [1, 1, 1, 1]);
      return out.texture;
    }
    const [first, second] = settings.half ? this.low : this.full;
    const g = { texin_position: r.g.position, texin_normal: r.g.normal };
    this.pass("ssao", first, { ...g, texin_noise: this.noise }, settings.kernel);
    // (the blurs read positions only with SSAO_BLUR_SKY 1; binding them always costs nothing)
    this.pass("ssao_blur_0", second, { texin_position: g.texin_position, texin_ssao: first.texture });
    this.pass("ssao_blur_1", first, { texin_position: g.texin_position, texin_ssao: second.texture });
    if (settings.half) this.pass("ssao_upsample", out, { texin_position: g.texin_position, texin_ssao: first.texture });
    for (const unit of Object.values(UNITS)) {       // no target left bound as an input
      gl.activeTexture(gl.TEXTURE0 + unit);
      gl.bindTexture(gl.TEXTURE_2D, null);
    }
    gl.activeTexture(gl.TEXTURE0);
    return out.texture;
  }

  // what exists now (tests: nothing while SSAO is off)
  summary() {
    const size = (pair) => pair && [pair[0].w, pair[0].h];
    return { full: size(this.full), low: size(this.low), noise: !!this.noise };
  }

  drop(t) {
    this.renderer.gl.deleteFramebuffer(t.fbo);
    this.renderer.gl.deleteTexture(t.texture);
  }

  release() {
    for (const t of [...(this.full || []), ...(this.low || [])]) this.drop(t);
    if (this.noise) this.renderer.gl.deleteTexture(this.noise);
    this.full = this.low = this.noise = null;
  }
}
