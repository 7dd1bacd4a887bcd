"""The project's real shaders: every program variant links on Mesa and validates as GLSL ES 3.00.

Each program's stages are preprocessed with every axis injected (as the meta-compiler does),
for a representative set of axis combinations: the defaults, every value of each axis with
the others at their defaults (dependent axes also with their condition met), a few combined
ones, and the bare files without any define (their own #ifndef defaults). Both targets link
on Mesa (a desktop context accepts `#version 300 es` through ARB_ES3_compatibility); every
text also goes through glslangValidator in one process call (ES 3.00 required, 330 as a
second opinion). Pure-Python checks pin which axes each stage actually tests.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

import shaderkit

SHADERS = Path(__file__).resolve().parents[2] / "shaders"
TARGETS = ("gl330", "es300")
SCREEN = "screen_pass.vert"

PROGRAMS = {  # name: (vertex, fragment)
    "tile": ("tile.vert", "tile.frag"),
    "shadowmap": ("shadowmap.vert", "shadowmap.frag"),
    "atmosphere_bg": (SCREEN, "atmosphere_bg.frag"),
    "ssao": (SCREEN, "ssao.frag"),
    "ssao_blur": (SCREEN, "ssao_blur.frag"),
    "compose": (SCREEN, "compose.frag"),
}

AXES = {  # name: (values, default)
    "OVERLAY_MODE": ((0, 1, 2, 3, 4, 5, 100, 101, 102, 103), 0),
    "OVERLAY_POSTSHADING": ((0, 1), 0),
    "NORMAL_MODE": ((0, 1), 1),
    "SSAO_ENABLED": ((0, 1), 0),
    "SSAO_KERNEL_SIZE": ((8, 16, 32, 64), 32),
    "SSAO_BLUR_DIRECTION": ((0, 1), 0),
    "CSM_ENABLED": ((0, 1), 0),
    "SHADOW_CASCADES": ((1, 2, 3, 4), 4),
    "CSM_HORIZON_FIX": ((0, 1), 0),
    "CSM_BIAS_FIX": ((0, 1), 0),
    "HEIGHT_LINES": ((0, 1, 2), 0),
    "OCTAHEDRAL_ENCODER": ((0, 1), 0),
    "CURTAIN_MODE": ((0, 1, 2, 3), 1),
    "DISTANCE_ENCODING": ((0, 1), 0),
    "SSAO_SAMPLE_GUARD": ((0, 1), 0),
    "SSAO_METHOD": ((0, 1), 0),
    "SSAO_HORIZON_REFINE": ((0, 1), 0),
    "SSAO_BLUR_SKY": ((0, 1), 0),
}

PROGRAM_AXES = {
    "tile": ("OVERLAY_MODE", "NORMAL_MODE", "CURTAIN_MODE", "OCTAHEDRAL_ENCODER", "DISTANCE_ENCODING"),
    "shadowmap": ("CURTAIN_MODE",),
    "atmosphere_bg": (),
    "ssao": ("SSAO_KERNEL_SIZE", "OCTAHEDRAL_ENCODER", "SSAO_SAMPLE_GUARD", "SSAO_METHOD", "SSAO_HORIZON_REFINE"),
    "ssao_blur": ("SSAO_BLUR_DIRECTION", "SSAO_BLUR_SKY"),
    "compose": ("OVERLAY_MODE", "OVERLAY_POSTSHADING", "SSAO_ENABLED", "CSM_ENABLED",
                "SHADOW_CASCADES", "HEIGHT_LINES", "OCTAHEDRAL_ENCODER", "CSM_HORIZON_FIX", "CSM_BIAS_FIX"),
}

# An axis that only matters under another one: sweep it with the condition met as well.
CONDITIONS = {
    "OVERLAY_POSTSHADING": [{"OVERLAY_MODE": m} for m in (100, 101, 102, 103)],
    "SHADOW_CASCADES": [{"CSM_ENABLED": 1}],
    "CSM_HORIZON_FIX": [{"CSM_ENABLED": 1}],
    "CSM_BIAS_FIX": [{"CSM_ENABLED": 1}],
    "SSAO_HORIZON_REFINE": [{"SSAO_METHOD": 1}],
}

COMBINED = {
    "tile": [
        {"OVERLAY_MODE": 4, "NORMAL_MODE": 0, "CURTAIN_MODE": 3, "OCTAHEDRAL_ENCODER": 1},
        {"OVERLAY_MODE": 5, "NORMAL_MODE": 0, "CURTAIN_MODE": 2},
        {"OVERLAY_MODE": 1, "CURTAIN_MODE": 0, "OCTAHEDRAL_ENCODER": 1},
    ],
    "shadowmap": [],
    "atmosphere_bg": [],
    "ssao": [{"SSAO_KERNEL_SIZE": 64, "OCTAHEDRAL_ENCODER": 1},
             {"SSAO_KERNEL_SIZE": 8, "OCTAHEDRAL_ENCODER": 1, "SSAO_SAMPLE_GUARD": 1}],
    "ssao_blur": [{"SSAO_BLUR_DIRECTION": 1, "SSAO_BLUR_SKY": 1}],
    "compose": [
        {"OVERLAY_MODE": 103, "OVERLAY_POSTSHADING": 1, "SSAO_ENABLED": 1, "CSM_ENABLED": 1,
         "SHADOW_CASCADES": 3, "HEIGHT_LINES": 1, "OCTAHEDRAL_ENCODER": 1},
        {"OVERLAY_MODE": 101, "SSAO_ENABLED": 1, "CSM_ENABLED": 1, "SHADOW_CASCADES": 1,
         "HEIGHT_LINES": 1},
        {"OVERLAY_MODE": 102, "OVERLAY_POSTSHADING": 1, "SSAO_ENABLED": 1, "HEIGHT_LINES": 2},
        {"OVERLAY_MODE": 100, "CSM_ENABLED": 1, "SHADOW_CASCADES": 2, "OCTAHEDRAL_ENCODER": 1},
    ],
}

# The axes each stage tests with every axis at its default (dependent ones appear only
# when their condition holds: see test_dependent_axes_are_tested_only_when_they_matter).
STAGE_AXES = {
    "screen_pass.vert": set(),
    "tile.vert": {"OVERLAY_MODE", "NORMAL_MODE", "CURTAIN_MODE"},
    "tile.frag": {"OVERLAY_MODE", "NORMAL_MODE", "CURTAIN_MODE", "OCTAHEDRAL_ENCODER", "DISTANCE_ENCODING"},
    "shadowmap.vert": {"CURTAIN_MODE"},
    "shadowmap.frag": set(),
    "atmosphere_bg.frag": set(),
    "ssao.frag": {"SSAO_KERNEL_SIZE", "OCTAHEDRAL_ENCODER", "SSAO_SAMPLE_GUARD", "SSAO_METHOD"},
    "ssao_blur.frag": {"SSAO_BLUR_DIRECTION", "SSAO_BLUR_SKY"},
    "compose.frag": {"OVERLAY_MODE", "SSAO_ENABLED", "CSM_ENABLED", "HEIGHT_LINES",
                     "OCTAHEDRAL_ENCODER"},
}


def unavailable(reason: str):
    """Skip on a developer machine; under CI (which has Mesa and glslang) fail instead."""
    if os.environ.get("CI") == "true":
        pytest.fail(f"{reason} (required when CI=true)", pytrace=False)
    pytest.skip(reason)


def defaults(program: str) -> dict[str, int]:
    return {name: AXES[name][1] for name in PROGRAM_AXES[program]}


def variant_defines(program: str) -> list[dict[str, int] | None]:
    """Representative axis combinations of one program; None = the bare files, no defines."""
    base = defaults(program)
    out: list[dict[str, int] | None] = [None, base]
    for name in PROGRAM_AXES[program]:
        for condition in [{}] + CONDITIONS.get(name, []):
            for value in AXES[name][0]:
                out.append({**base, **condition, name: value})
    out += [{**base, **combo} for combo in COMBINED[program]]
    unique, seen = [], set()
    for defines in out:
        key = None if defines is None else tuple(sorted(defines.items()))
        if key not in seen:
            seen.add(key)
            unique.append(defines)
    return unique


def label(program: str, defines: dict[str, int] | None) -> str:
    if defines is None:
        return f"{program}[no defines]"
    changed = {k: v for k, v in defines.items() if v != AXES[k][1]}
    return f"{program}[{', '.join(f'{k}={v}' for k, v in changed.items()) or 'defaults'}]"


@pytest.fixture(scope="module")
def ctx():
    """One headless context for this module (shaderkit's one factory)."""
    from shaderkit.errors import CompilerUnavailableError
    from shaderkit.gl import create_context

    try:
        context = create_context()
    except CompilerUnavailableError as err:
        unavailable(str(err))
    assert context.error == "GL_NO_ERROR"
    yield context
    assert context.error == "GL_NO_ERROR"
    context.release()


@pytest.fixture(scope="module")
def preprocessor():
    return shaderkit.Preprocessor(include_dirs=[str(SHADERS)])


def unit_of(pp, stage: str, defines: dict[str, int] | None, target: str):
    injected = {k: str(v) for k, v in (defines or {}).items()}
    return pp.preprocess(str(SHADERS / stage), defines=injected, target=target)


@pytest.fixture(scope="module")
def variants(preprocessor):
    """[(label, target, vertex Unit, fragment Unit)], one per distinct pair of texts."""
    out, seen = [], set()
    for program, (vert, frag) in PROGRAMS.items():
        for defines in variant_defines(program):
            for target in TARGETS:
                vu = unit_of(preprocessor, vert, defines, target)
                fu = unit_of(preprocessor, frag, defines, target)
                if (vu.text, fu.text) not in seen:
                    seen.add((vu.text, fu.text))
                    out.append((label(program, defines), target, vu, fu))
    return out


def located(unit, log: str) -> str:
    """The driver log with each `0:LINE` mapped back to file:line."""
    def repl(m):
        path, line = unit.locate(int(m.group(1)))
        return f"{os.path.relpath(path, SHADERS.parent)}:{line}"
    return re.sub(r"\b0:(\d+)", repl, log)


def test_every_stage_file_has_a_header_and_no_version():
    for path in sorted(SHADERS.glob("*")):
        if path.suffix not in (".vert", ".frag", ".glsl"):
            continue
        lines = path.read_text().splitlines()
        assert lines and lines[0].startswith(f"// {path.name}:"), path.name
        assert not any(line.lstrip().startswith("#version") for line in lines), path.name
        header = "\n".join(line for line in lines if line.startswith("//"))
        assert "Defines read" in header and "Includes" in header, path.name


@pytest.mark.parametrize("stage", sorted(STAGE_AXES))
def test_each_stage_tests_only_the_axes_it_needs(preprocessor, stage):
    every_axis = {name: default for name, (_, default) in AXES.items()}
    for target in TARGETS:
        unit = unit_of(preprocessor, stage, every_axis, target)
        assert set(unit.tested) & set(AXES) == STAGE_AXES[stage], (stage, target)


def test_dependent_axes_are_tested_only_when_they_matter(preprocessor):
    every_axis = {name: default for name, (_, default) in AXES.items()}
    for over, expected in [({"OVERLAY_MODE": 101}, "OVERLAY_POSTSHADING"),
                           ({"CSM_ENABLED": 1}, "SHADOW_CASCADES"), ({"CSM_ENABLED": 1}, "CSM_HORIZON_FIX"),
                           ({"CSM_ENABLED": 1}, "CSM_BIAS_FIX")]:
        unit = unit_of(preprocessor, "compose.frag", {**every_axis, **over}, "es300")
        assert expected in unit.tested
    for stage in ("tile.vert", "tile.frag"):  # compose-only overlays leave the tile code alone
        texts = {tuple(line for line in unit_of(preprocessor, stage, {**every_axis, "OVERLAY_MODE": m},
                                                "es300").lines
                       if not line.startswith("#define OVERLAY_MODE "))
                 for m in (0, 100, 101, 102, 103)}
        assert len(texts) == 1, stage


@pytest.mark.parametrize("stage,defines", [
    ("tile.frag", {"OVERLAY_MODE": 6}), ("compose.frag", {"OVERLAY_MODE": 99}),
    ("tile.vert", {"NORMAL_MODE": 2}), ("tile.vert", {"CURTAIN_MODE": 4}),
    ("ssao.frag", {"SSAO_KERNEL_SIZE": 65}), ("compose.frag", {"CSM_ENABLED": 1, "SHADOW_CASCADES": 5}),
    ("compose.frag", {"OCTAHEDRAL_ENCODER": 2}), ("compose.frag", {"CSM_ENABLED": 1, "CSM_HORIZON_FIX": 2}),
    ("compose.frag", {"CSM_ENABLED": 1, "CSM_BIAS_FIX": 2}), ("ssao_blur.frag", {"SSAO_BLUR_DIRECTION": 2}),
    ("ssao.frag", {"SSAO_SAMPLE_GUARD": 2}), ("ssao.frag", {"SSAO_METHOD": 1, "SSAO_HORIZON_REFINE": 2}), ("ssao_blur.frag", {"SSAO_BLUR_SKY": 2}),
])
def test_a_value_outside_an_axis_is_an_error(preprocessor, stage, defines):
    unit = unit_of(preprocessor, stage, defines, "es300")
    assert any(line.lstrip().startswith("#error") for line in unit.lines), (stage, defines)


@pytest.mark.gl
def test_every_variant_links_on_mesa(ctx, variants):
    import moderngl

    assert len(variants) > 100  # the matrix did not collapse
    failures = []
    for name, target, vu, fu in variants:
        try:
            program = ctx.program(vertex_shader=vu.text, fragment_shader=fu.text)
        except moderngl.Error as err:
            text = str(err)
            unit = vu if "vertex_shader" in text.split("=====")[0] else fu
            failures.append(f"{name} {target}:\n{located(unit, text)}")
        else:
            program.release()
    assert ctx.error == "GL_NO_ERROR"
    assert not failures, "\n\n".join(failures)


def test_every_variant_validates_with_glslang(variants, tmp_path):
    glslang = shutil.which("glslangValidator")
    if glslang is None:
        unavailable("glslangValidator not found (apt-get install glslang-tools)")
    files: dict[str, object] = {}
    seen = set()
    for k, (name, target, vu, fu) in enumerate(variants):
        for unit in (vu, fu):
            if unit.text in seen:
                continue
            seen.add(unit.text)
            path = tmp_path / f"v{k:03d}_{target}_{Path(unit.path).stem}{Path(unit.path).suffix}"
            path.write_text(unit.text)
            files[str(path)] = (name, unit)
    assert any("es300" in p for p in files)
    result = subprocess.run([glslang, *files], capture_output=True, text=True, timeout=120)
    if result.returncode != 0:
        report = []
        for block in re.split(r"\n(?=/)", result.stdout):
            path = block.split("\n", 1)[0].strip()
            if path in files and "ERROR" in block:
                name, unit = files[path]
                report.append(f"{name} {Path(path).name}:\n{located(unit, block)}")
        pytest.fail("\n\n".join(report) or result.stdout + result.stderr, pytrace=False)


# -- the encodings on the GPU against the REFERENCE formulas (section 5) -------------------------

PROBE_FRAG = """\
#include "precision.glsl"
#include "encoder.glsl"
#include "hashing.glsl"
uniform highp sampler2D probe_in;    // xyz normal, w distance
uniform highp usampler2D probe_ids;  // r: id to hash
layout(location = 0) out highp uvec4 probe_codes;  // hash, normal code x, y, distance code
layout(location = 1) out highp vec4 probe_decoded;  // decoded normal, decoded distance
void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    highp vec4 v = texelFetch(probe_in, texel, 0);
    highp uint id = texelFetch(probe_ids, texel, 0).r;
    highp uvec2 code = octahedral_encode(v.xyz);
    highp uint dist_code = distance_encode_log32(v.w);
    probe_codes = uvec4(id_hash(id), code, dist_code);
    probe_decoded = vec4(octahedral_decode(code), distance_decode_log32(dist_code));
}
"""


def reference_hash(a: int) -> int:
    m = 0xFFFFFFFF
    b = (a + 2127912214 + (a << 12)) & m
    b = (b ^ 3345072700) ^ (b >> 19)
    b = (b + 374761393 + (b << 5)) & m
    b = ((b + 3551683692) & m) ^ ((b << 9) & m)
    b = (b + 4251993797 + (b << 3)) & m
    b = (b ^ 3042660105) ^ (b >> 16)
    return b


def probe_vectors(np):
    s = 1 / np.sqrt(2)
    hard = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1), (0.3, 0.2, -0.0),
            (s, s, 0), (s, -s, 0), (-s, s, 0), (-s, -s, 0), (1e-20, 2e-20, -3e-20), (3, -4, 12)]
    hard += [(x, y, z) for x in (1, -1) for y in (1, -1) for z in (1, -1)]  # octant centres
    for eps in (1e-4, -1e-4):  # |x| + |y| = 1 -+ epsilon
        hard += [(0.5 + eps, 0.5, 1e-3), (-0.25, 0.75 + eps, -1e-3), (0.6 + eps, -0.4, -1e-3)]
    rng = np.random.default_rng(20231120)
    rand = rng.normal(size=(2000, 3))
    vectors = np.vstack([np.array(hard, dtype=np.float64), rand])
    return vectors, len(hard)


@pytest.mark.gl
@pytest.mark.parametrize("encoder", [0, 1])
def test_encodings_match_the_reference(ctx, tmp_path, encoder):
    np = pytest.importorskip("numpy")
    (tmp_path / "probe.frag").write_text(PROBE_FRAG)
    pp = shaderkit.Preprocessor(include_dirs=[str(SHADERS)])
    defines = {"OCTAHEDRAL_ENCODER": str(encoder)}
    vs = pp.preprocess(str(SHADERS / SCREEN), target="gl330").text
    fs = pp.preprocess(str(tmp_path / "probe.frag"), defines=defines, target="gl330").text
    program = ctx.program(vertex_shader=vs, fragment_shader=fs)

    vectors, n_hard = probe_vectors(np)
    n = len(vectors)
    dists = np.concatenate([[0.5, 1.0, 1000.0, 442413.0 * 1.001, 10.0, 250000.0],
                            np.full(n - 6, 2.0)])
    ids = np.array([0, 1, 2, 3, 255, 65535, 12345678, 0xFFFFFFFF] + list(range(8, n)),
                   dtype=np.uint32)
    inputs = np.hstack([vectors, dists[:, None]]).astype(np.float32)
    tex_in = ctx.texture((n, 1), 4, inputs.tobytes(), dtype="f4")
    tex_ids = ctx.texture((n, 1), 1, ids.tobytes(), dtype="u4")
    for tex in (tex_in, tex_ids):
        tex.filter = (ctx.NEAREST, ctx.NEAREST)
    out_codes = ctx.texture((n, 1), 4, dtype="u4")
    out_decoded = ctx.texture((n, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[out_codes, out_decoded])
    tex_in.use(0)
    tex_ids.use(1)
    program["probe_in"].value = 0
    program["probe_ids"].value = 1
    fbo.use()
    ctx.disable(ctx.DEPTH_TEST)
    ctx.vertex_array(program, []).render(vertices=3)
    codes = np.frombuffer(out_codes.read(), dtype=np.uint32).reshape(n, 4)
    decoded = np.frombuffer(out_decoded.read(), dtype=np.float32).reshape(n, 4).astype(np.float64)
    assert ctx.error == "GL_NO_ERROR"

    assert [int(h) for h in codes[:8, 0]] == [reference_hash(int(a)) for a in ids[:8]]
    assert [int(h) for h in codes[8:200, 0]] == [reference_hash(int(a)) for a in ids[8:200]]

    assert codes[0, 3] == 0 and codes[1, 3] == 0 and codes[3, 3] == 0xFFFFFFFF
    for k in (2, 4, 5):  # log distance: float32 arithmetic, about 2e-7 relative in log(d)
        expected = np.log(dists[k]) / 13 * 4294967295
        assert abs(int(codes[k, 3]) - expected) <= 2e-6 * expected
        assert decoded[k, 3] == pytest.approx(dists[k], rel=1e-5)

    unit = vectors / np.linalg.norm(vectors, axis=1)[:, None]
    back = decoded[:, :3] / np.linalg.norm(decoded[:, :3], axis=1)[:, None]
    # atan2(|a x b|, a.b): arccos of a dot product near 1 would drown 0.001 deg in rounding
    err = np.degrees(np.arctan2(np.linalg.norm(np.cross(unit, back), axis=1), np.sum(unit * back, axis=1)))
    up = unit[:, 2] >= 0
    if encoder == 1:  # correct: max 0.0037 deg over the sphere (plus float32 decoding)
        assert err.max() < 0.0045, (err.argmax(), err.max())
        assert err[n_hard:].mean() < 0.002
    else:  # original: fine upwards, about half of the downward normals decode wrongly
        assert err[up].max() < 0.008  # REFERENCE: 0.0073 deg (float32 decoding adds a little)
        wrong = err[n_hard:][~up[n_hard:]] > 1.0
        assert 0.35 < wrong.mean() < 0.65
        assert err[~up].max() > 90.0


# -- a tiny frame: sky buffer, one tile into the G-buffer, compose ---------------------------------

O = 20037508.342789244


def perspective(np, fov_deg=60.0, aspect=1.0, near=1.0, far=1e6):
    f = 1.0 / np.tan(np.radians(fov_deg) / 2)
    return np.array([[f / aspect, 0, 0, 0], [0, f, 0, 0],
                     [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                     [0, 0, -1, 0]])


@pytest.mark.gl
def test_one_tile_frame(ctx, preprocessor):
    """A planar ramp tile seen from above: G-buffer contents, then compose and the sky."""
    np = pytest.importorskip("numpy")
    from shaderkit.renderer.scene.ubo_blocks import CAMERA_CONFIG, SHADOW_CONFIG, SHARED_CONFIG

    size = 64
    zoom, tx, ty = 12, 2192, 2650  # TMS, near 47 N
    width = 2 * O / 2 ** zoom
    x0, y0 = -O + tx * width, -O + ty * width
    cam = np.array([x0 + width / 2, y0 + width / 2, 20000.0])
    proj = perspective(np)
    camera = CAMERA_CONFIG.pack({"position": (*cam, 1.0), "proj": proj, "view_proj": proj,
                                 "inv_view_proj": np.linalg.inv(proj), "inv_proj": np.linalg.inv(proj),
                                 "viewport_size": (size, size)})
    col, row = np.meshgrid(np.arange(65), np.arange(65))
    raw = (8 * (1000 + 10 * col + 5 * row)).astype(np.uint16)  # metres rise east and south
    quads = [(r * 65 + c, (r + 1) * 65 + c, r * 65 + c + 1, r * 65 + c + 1, (r + 1) * 65 + c,
              (r + 1) * 65 + c + 1) for r in range(64) for c in range(64)]

    def build(stage_v, stage_f, defines):
        v = unit_of(preprocessor, stage_v, defines, "gl330").text
        f = unit_of(preprocessor, stage_f, defines, "gl330").text
        program = ctx.program(vertex_shader=v, fragment_shader=f)
        for name, binding in (("shared_config", 0), ("camera_config", 1), ("shadow_config", 2)):
            if name in program:
                program[name].binding = binding
        return program

    blocks = [ctx.buffer(data) for data in (SHARED_CONFIG.pack({"phong_enabled": 1}), camera,
                                            SHADOW_CONFIG.pack())]
    for binding, buffer in enumerate(blocks):
        buffer.bind_to_uniform_block(binding)
    height = ctx.texture((65, 65), 1, raw.tobytes(), dtype="u2")
    ortho = ctx.texture((4, 4), 3, bytes([200, 100, 50] * 16))
    index = ctx.buffer(np.array(quads, dtype=np.int32).tobytes())
    sky = ctx.texture((1, size), 4, dtype="f1")
    gbuffer = [ctx.texture((size, size), 3, dtype="f1"), ctx.texture((size, size), 4, dtype="f4"),
               ctx.texture((size, size), 2, dtype="u2"), ctx.texture((size, size), 1, dtype="u4")]
    for tex in [height, ortho, sky, *gbuffer]:
        tex.filter = (ctx.NEAREST, ctx.NEAREST)
    ctx.disable(ctx.DEPTH_TEST)
    ctx.framebuffer([sky]).use()
    ctx.vertex_array(build(SCREEN, "atmosphere_bg.frag", {}), []).render(vertices=3)
    sky_rgb = np.frombuffer(sky.read(), np.uint8).reshape(size, 4)[:, :3] / 255.0

    expected = np.array([-10.0, 5.0, width / 64])  # n ~ (-dz/dx, -dz/dy, 1) * cell, before 1/cos
    for defines in ({}, {"NORMAL_MODE": 0, "OCTAHEDRAL_ENCODER": 1}):
        program = build("tile.vert", "tile.frag", {**defaults("tile"), **defines})
        program["tile_bounds"].value = (x0 - cam[0], y0 - cam[1], x0 + width - cam[0], y0 + width - cam[1])
        program["height_texture"].value = 0
        program["ortho_texture"].value = 1
        height.use(0)
        ortho.use(1)
        fbo = ctx.framebuffer(gbuffer, ctx.depth_renderbuffer((size, size)))
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, -1.0, depth=1.0)
        ctx.enable(ctx.DEPTH_TEST)
        ctx.vertex_array(program, [], index_buffer=index, index_element_size=4).render(vertices=6 * 64 * 64)
        ctx.disable(ctx.DEPTH_TEST)
        pos = np.frombuffer(gbuffer[1].read(), np.float32).reshape(size, size, 4)
        code = np.frombuffer(gbuffer[2].read(), np.uint16).reshape(size, size, 2)
        albedo = np.frombuffer(gbuffer[0].read(), np.uint8).reshape(size, size, 3)
        logd = np.frombuffer(gbuffer[3].read(), np.uint32).reshape(size, size)
        assert (pos[20:44, 20:44, 3] > 0).all() and (pos[:4, :4, 3] < 0).all(), defines
        p = pos[32, 32]
        lat = 2 * (np.arctan(np.exp((p[1] + cam[1]) * np.pi / O)) - np.pi / 4)
        assert p[3] == pytest.approx(np.linalg.norm(p[:3]), rel=1e-5)
        assert (p[2] + cam[2]) * np.cos(lat) == pytest.approx(1000 + 10 * 32 + 5 * 32, abs=10)
        assert logd[32, 32] == pytest.approx(np.log(p[3]) / 13 * 4294967295, rel=1e-6)
        assert tuple(albedo[32, 32]) == (200, 100, 50)
        e = code[32, 32] / 65535.0 * 2 - 1  # upper hemisphere: both encoders agree
        n = np.array([e[0], e[1], 1 - abs(e[0]) - abs(e[1])])
        want = expected * np.array([1 / np.cos(lat), 1 / np.cos(lat), 1])
        assert n / np.linalg.norm(n) == pytest.approx(want / np.linalg.norm(want), abs=2e-3), defines

    for k, tex in enumerate(gbuffer):
        tex.use(k)
    sky.use(4)
    out = ctx.texture((size, size), 4, dtype="f1")
    for defines in ({}, {"HEIGHT_LINES": 1, "OVERLAY_MODE": 101, "OCTAHEDRAL_ENCODER": 1}):
        program = build(SCREEN, "compose.frag", {**defaults("compose"), **defines})
        for k, name in enumerate(("texin_albedo", "texin_position", "texin_normal")):
            program[name].value = k
        program["texin_atmosphere"].value = 4
        ctx.framebuffer([out]).use()
        ctx.vertex_array(program, []).render(vertices=3)
        rgb = np.frombuffer(out.read(), np.uint8).reshape(size, size, 4)[..., :3] / 255.0
        assert rgb[32, 32].max() > 0.05, defines  # lit terrain, not black
        assert np.abs(rgb[0, 0] - sky_rgb[0]).max() < 1.5 / 255, defines  # sky pixel = sky buffer
    assert ctx.error == "GL_NO_ERROR"
    # the camera looks straight down: every row sees in-scattered light over black ground,
    # bluish because blue scatters most
    assert (sky_rgb[:, 2] >= sky_rgb[:, 0]).all() and sky_rgb.max() > 0.05
