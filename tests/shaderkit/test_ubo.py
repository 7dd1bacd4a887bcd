"""std140 blocks: our layout against REFERENCE.md and the driver, packing, generated GLSL."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import os
import shutil
import subprocess

import jinja2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shaderkit.errors import CompilerUnavailableError, UsageError
from shaderkit.gl import create_context
from shaderkit.renderer.scene.ubo_blocks import (
    CAMERA_CONFIG,
    DEFAULT_HEADER_DIR,
    SHADOW_CONFIG,
    SHARED_CONFIG,
    TERRAIN_BLOCKS,
)
from shaderkit.ubo import (
    TYPES,
    Field,
    UniformBlock,
    create_template_environment,
    header_filename,
    render_block_glsl,
    write_block_headers,
)

# REFERENCE.md section 2: offset of every member, and the block sizes.
REFERENCE_OFFSETS = {
    "shared_config": (160, [
        ("sun_light", 0), ("sun_light_dir", 16), ("amb_light", 32), ("material_color", 48),
        ("material_light_response", 64), ("curtain_settings", 80), ("overlay_strength", 96),
        ("ssao_falloff_to_value", 100), ("pad0", 104), ("pad1", 108), ("phong_enabled", 112),
        ("wireframe_mode", 116), ("normal_mode", 120), ("overlay_mode", 124),
        ("overlay_postshading_enabled", 128), ("ssao_enabled", 132), ("ssao_kernel", 136),
        ("ssao_range_check", 140), ("ssao_blur_kernel_size", 144),
        ("height_lines_enabled", 148), ("csm_enabled", 152),
        ("overlay_shadowmaps_enabled", 156)]),
    "camera_config": (416, [
        ("position", 0), ("view", 16), ("proj", 80), ("view_proj", 144),
        ("inv_view_proj", 208), ("inv_view", 272), ("inv_proj", 336),
        ("viewport_size", 400), ("pad", 408)]),
    "shadow_config": (352, [
        ("light_space_view_proj_matrix", 0), ("cascade_planes", 256),
        ("shadowmap_size", 336), ("pad", 344)]),
}


def _unavailable(reason: str):
    """Skip with the reason; under CI (which has Mesa and glslang) fail instead."""
    if os.environ.get("CI") == "true":
        pytest.fail(reason)
    pytest.skip(reason)


def _block(*specs) -> UniformBlock:
    return UniformBlock("test_block", "tb", 0, [Field(f"m{i}", t, array=a)
                                                for i, (t, a) in enumerate(specs)])


# --- layout (no GL) ---------------------------------------------------------------------

@pytest.mark.parametrize("block", TERRAIN_BLOCKS, ids=lambda b: b.name)
def test_terrain_blocks_match_reference_offsets(block):
    size, offsets = REFERENCE_OFFSETS[block.name]
    assert block.size == size
    assert [(m.name, m.offset) for m in block.layout()] == offsets


def test_bindings_and_instances_are_the_originals():
    assert [(b.name, b.instance, b.binding) for b in TERRAIN_BLOCKS] == [
        ("shared_config", "conf", 0), ("camera_config", "camera", 1),
        ("shadow_config", "shadow", 2)]


def test_vec3_trap_float_packs_into_the_fourth_component():
    assert [m.offset for m in _block(("vec3", None), ("float", None)).layout()] == [0, 12]
    assert [m.offset for m in _block(("float", None), ("vec3", None)).layout()] == [0, 16]
    assert [m.offset for m in _block(("vec3", None), ("vec2", None)).layout()] == [0, 16]
    assert [m.offset for m in _block(("float", None), ("vec2", None)).layout()] == [0, 8]


def test_arrays_and_matrix_columns_round_up_to_16():
    block = _block(("float", 5), ("vec2", 2), ("mat3", None), ("float", None),
                   ("mat2x3", 2), ("bvec3", None), ("uint", None))
    assert block.layout() == [("m0", 0, 80, 16), ("m1", 80, 32, 16), ("m2", 112, 48, 0),
                              ("m3", 160, 4, 0), ("m4", 176, 64, 32), ("m5", 240, 12, 0),
                              ("m6", 252, 4, 0)]
    assert block.size == 256
    assert block.field("m2").matrix_stride == 16 and block.field("m3").matrix_stride == 0


# --- packing ----------------------------------------------------------------------------

def test_defaults_follow_the_reference():
    conf = SHARED_CONFIG.defaults()
    np.testing.assert_allclose(conf["sun_light_dir"], [1 / math.sqrt(3), -1 / math.sqrt(3),
                                                       -1 / math.sqrt(3), 0], rtol=1e-6)
    assert conf["normal_mode"] == 1 and conf["ssao_kernel"] == 32 and conf["phong_enabled"] == 0
    np.testing.assert_array_equal(conf["curtain_settings"], [1, 0, 150, 0])
    np.testing.assert_array_equal(conf["material_light_response"], [1.5, 3.0, 0.0, 32.0])
    np.testing.assert_array_equal(CAMERA_CONFIG.defaults()["inv_proj"], np.eye(4))
    assert SHADOW_CONFIG.defaults()["light_space_view_proj_matrix"].shape == (4, 4, 4)


def test_pack_places_values_at_their_offsets():
    data = SHARED_CONFIG.pack({"sun_light": (0.25, 0.5, 0.75, 2.0), "ssao_kernel": 7})
    assert len(data) == 160
    assert np.frombuffer(data, "<f4", 4, 0).tolist() == [0.25, 0.5, 0.75, 2.0]
    assert np.frombuffer(data, "<u4", 1, 136)[0] == 7
    assert np.frombuffer(data, "<f4", 2, 96).tolist() == [0.5, 0.5]  # defaults kept


def test_matrices_are_stored_column_major():
    m = np.arange(16, dtype=np.float32).reshape(4, 4)  # m[row, col]
    data = CAMERA_CONFIG.pack({"proj": m})
    columns = np.frombuffer(data, "<f4", 16, 80).reshape(4, 4)
    np.testing.assert_array_equal(columns, m.T)
    mat3 = _block(("mat3", None)).pack({"m0": np.arange(9).reshape(3, 3)})
    np.testing.assert_array_equal(np.frombuffer(mat3, "<f4").reshape(3, 4)[:, :3],
                                  np.arange(9).reshape(3, 3).T)


def test_round_trip_of_every_terrain_block():
    rng = np.random.default_rng(1)
    for block in TERRAIN_BLOCKS:
        values = {f.name: (rng.integers(0, 9, f.value_shape) if f.glsl_type.base == "uint"
                           else rng.standard_normal(f.value_shape)) for f in block.fields}
        back = block.unpack(block.pack(values))
        for name, value in values.items():
            np.testing.assert_allclose(back[name], np.asarray(value, np.float32), err_msg=name)
        assert block.pack(back) == block.pack(values)


_ELEMENTS = {"float": st.floats(-1e6, 1e6, width=32), "int": st.integers(-(2**31), 2**31 - 1),
             "uint": st.integers(0, 2**32 - 1), "bool": st.booleans()}
_VALUE_DTYPES = {"float": np.float32, "int": np.int64, "uint": np.int64, "bool": np.bool_}
_SPECS = st.lists(st.tuples(st.sampled_from(sorted(TYPES)), st.none() | st.integers(1, 4)),
                  min_size=1, max_size=8)


@settings(max_examples=40, derandomize=True, database=None)
@given(data=st.data(), specs=_SPECS)
def test_pack_unpack_round_trip_property(data, specs):
    block = _block(*specs)
    values = {}
    for f in block.fields:
        count = int(np.prod(f.value_shape, dtype=int))
        flat = data.draw(st.lists(_ELEMENTS[f.glsl_type.base], min_size=count, max_size=count))
        values[f.name] = np.array(flat, _VALUE_DTYPES[f.glsl_type.base]).reshape(f.value_shape)
    back = block.unpack(block.pack(values))
    for f in block.fields:
        np.testing.assert_array_equal(back[f.name], values[f.name], err_msg=f.name)


@pytest.mark.parametrize("values, pattern", [
    ({"sun_lite": (1, 1, 1, 1)}, "no field 'sun_lite'; did you mean 'sun_light'"),
    ({"sun_light": (1, 2, 3)}, r"shared_config\.sun_light: expected shape \(4,\)"),
    ({"sun_light": "red"}, r"shared_config\.sun_light: expected numbers"),
    ({"overlay_strength": True}, r"shared_config\.overlay_strength: expected numbers"),
    ({"overlay_strength": None}, r"shared_config\.overlay_strength: expected numbers"),
    ({"ssao_kernel": 3.0}, r"shared_config\.ssao_kernel: expected integers"),
    ({"ssao_kernel": -1}, r"shared_config\.ssao_kernel: .* out of uint range"),
    ({"ssao_kernel": 2**32}, r"shared_config\.ssao_kernel: .* out of uint range"),
    ({"overlay_strength": float("nan")}, r"shared_config\.overlay_strength: NaN"),
    ({"overlay_strength": 1e39}, r"shared_config\.overlay_strength: .* float32 range"),
    ({"sun_light": [[1, 2], [3]]}, r"shared_config\.sun_light: cannot read"),
])
def test_bad_values_raise_usage_error_naming_the_field(values, pattern):
    with pytest.raises(UsageError, match=pattern):
        SHARED_CONFIG.pack(values)


def test_value_checks_by_kind():
    assert _block(("int", None)).unpack(_block(("int", None)).pack({"m0": -(2**31)})) == {
        "m0": -(2**31)}
    with pytest.raises(UsageError, match="out of int range"):
        _block(("int", None)).pack({"m0": 2**31})
    with pytest.raises(UsageError, match="out of bool range"):
        _block(("bvec2", None)).pack({"m0": (0, 2)})
    assert _block(("bvec2", None)).unpack(_block(("bvec2", None)).pack({"m0": (True, 0)})
                                          )["m0"].tolist() == [True, False]
    nan = SHARED_CONFIG.pack({"overlay_strength": float("nan")}, allow_nan=True)
    assert math.isnan(SHARED_CONFIG.unpack(nan)["overlay_strength"])
    with pytest.raises(UsageError, match="expected 160 bytes, got 16"):
        SHARED_CONFIG.unpack(bytes(16))
    with pytest.raises(UsageError, match="must be a mapping"):
        SHARED_CONFIG.pack([("sun_light", (1, 1, 1, 1))])
    assert issubclass(UsageError, ValueError)


@pytest.mark.parametrize("make, pattern", [
    (lambda: Field("x", "vec5"), "unsupported type 'vec5'"),
    (lambda: Field("2x", "float"), "not a GLSL identifier"),
    (lambda: Field("gl_x", "float"), "reserved"),
    (lambda: Field("a__b", "float"), "reserved"),
    (lambda: Field("uniform", "float"), "reserved"),
    (lambda: Field("x", "float", array=0), "array size must be a positive int"),
    (lambda: UniformBlock("b", "i", 0, [Field("x", "float"), Field("x", "int")]), "duplicate"),
    (lambda: UniformBlock("b", "i", -1, [Field("x", "float")]), "binding must be"),
    (lambda: UniformBlock("b", "i", 0, []), "non-empty"),
    (lambda: UniformBlock("b", "i", 0, [Field("x", "vec2", default=(1, 2, 3))]),
     r"b\.x: expected shape \(2,\)"),
    (lambda: UniformBlock("b", "i", 0, [Field("x", "float", doc="\u00b0C")]), "ASCII"),
])
def test_bad_declarations_raise_usage_error(make, pattern):
    with pytest.raises(UsageError, match=pattern):
        make()


# --- generated GLSL ---------------------------------------------------------------------

def test_checked_in_headers_are_current():
    for block in TERRAIN_BLOCKS:
        text = (DEFAULT_HEADER_DIR / header_filename(block)).read_text(encoding="utf-8")
        assert text == render_block_glsl(block), "regenerate: python -m shaderkit.renderer.scene.ubo_blocks"


def test_header_text():
    text = render_block_glsl(SHADOW_CONFIG)
    guard = "SHADERKIT_UBO_SHADOW_CONFIG_GLSL"
    assert f"#ifndef {guard}\n#define {guard}\n" in text
    assert "do not edit" in text and "Binding point 2" in text and "layout(binding" in text
    assert "layout(std140) uniform shadow_config {\n" in text and "\n} shadow;\n" in text
    assert "    highp float cascade_planes[5];  " in text and "// 256 (stride 16)" in text
    assert text.endswith("#endif  // SHADERKIT_UBO_SHADOW_CONFIG_GLSL\n")
    odd = UniformBlock("b", "i", 0, [Field("x", "float", doc="two\nlines \\")])
    assert "highp float x;  // 0  two lines\n" in render_block_glsl(odd)


def test_templates_are_strict():
    env = create_template_environment()
    assert env.undefined is jinja2.StrictUndefined
    with pytest.raises(jinja2.UndefinedError):
        env.get_template("ubo_block.glsl.j2").render(block=SHADOW_CONFIG)


def test_write_block_headers_rewrites_only_changed_files(tmp_path):
    out = tmp_path / "ubo"
    assert [p.name for p in write_block_headers(TERRAIN_BLOCKS, out)] == [
        "shared_config.glsl", "camera_config.glsl", "shadow_config.glsl"]
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    assert write_block_headers(TERRAIN_BLOCKS, out) == []
    (out / "camera_config.glsl").write_text("stale", encoding="utf-8")
    assert [p.name for p in write_block_headers(TERRAIN_BLOCKS, out)] == ["camera_config.glsl"]
    assert (out / "shadow_config.glsl").stat().st_mtime_ns == stamps["shadow_config.glsl"]
    assert sorted(p.name for p in out.iterdir()) == sorted(stamps)  # no temp files left
    with pytest.raises(UsageError, match="share a name"):
        write_block_headers([SHADOW_CONFIG, SHADOW_CONFIG], out)


def _uses(block: UniformBlock) -> str:
    """A float expression reading every member, so the driver keeps all of them active."""
    terms = []
    for f in block.fields:
        ref = f"{block.instance}.{f.name}"
        ref += f"[{f.array - 1}]" if f.array is not None else ""
        ref += f"[{f.glsl_type.columns - 1}]" if f.glsl_type.is_matrix else ""
        ref += ".y" if f.glsl_type.rows > 1 else ""
        terms.append(f"float({ref})")
    return " + ".join(terms)


def _fragment(version: str, blocks) -> str:
    headers = "".join(render_block_glsl(b) for b in blocks)
    precision = "precision highp float;\n" if version.endswith("es") else ""
    total = " + ".join(f"({_uses(b)})" for b in blocks)
    return (f"#version {version}\n{precision}{headers}out vec4 frag_color;\n"
            f"void main() {{ frag_color = vec4({total}); }}\n")


def _vertex(version: str, blocks) -> str:
    headers = "".join(render_block_glsl(b) for b in blocks)
    total = " + ".join(f"({_uses(b)})" for b in blocks)
    return f"#version {version}\n{headers}void main() {{ gl_Position = vec4({total}); }}\n"


@pytest.mark.parametrize("version", ["330", "300 es"])
def test_headers_validate_with_glslang(version, tmp_path):
    tool = shutil.which("glslangValidator")
    if tool is None:
        _unavailable("glslangValidator is not on PATH")
    (tmp_path / "ubo.vert").write_text(_vertex(version, TERRAIN_BLOCKS), encoding="utf-8")
    (tmp_path / "ubo.frag").write_text(_fragment(version, TERRAIN_BLOCKS), encoding="utf-8")
    # -l links both stages: ES requires the blocks' member precisions to agree across them.
    done = subprocess.run([tool, "-l", "ubo.vert", "ubo.frag"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


# --- on the driver ----------------------------------------------------------------------

GL_UNIFORM_SIZE, GL_UNIFORM_BLOCK_INDEX = 0x8A38, 0x8A3A
GL_UNIFORM_OFFSET, GL_UNIFORM_ARRAY_STRIDE, GL_UNIFORM_MATRIX_STRIDE = 0x8A3B, 0x8A3C, 0x8A3D
GL_INVALID_INDEX = 0xFFFFFFFF
EGL_DRAW, EGL_READ = 0x3059, 0x305A


class DriverGL:
    """A moderngl context plus the raw GL reflection calls moderngl does not expose.

    Creating a standalone context makes it current; ``current()`` switches to it and back,
    so a context other fixtures hold stays current for their tests.
    """

    def __init__(self):
        self.egl = egl = ctypes.CDLL(ctypes.util.find_library("EGL") or "libEGL.so.1")
        for name in ("eglGetCurrentDisplay", "eglGetCurrentContext", "eglGetCurrentSurface",
                     "eglGetProcAddress"):
            getattr(egl, name).restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        egl.eglGetCurrentSurface.argtypes = [ctypes.c_int]
        egl.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
        previous = self._current_state()
        self.ctx = create_context()
        self.state = self._current_state()
        self._make_current(previous)
        u32p, i32p = ctypes.POINTER(ctypes.c_uint32), ctypes.POINTER(ctypes.c_int32)
        self.get_uniform_indices = self._function(
            "glGetUniformIndices", ctypes.c_uint32, ctypes.c_int32,
            ctypes.POINTER(ctypes.c_char_p), u32p)
        self.get_active_uniformsiv = self._function(
            "glGetActiveUniformsiv", ctypes.c_uint32, ctypes.c_int32, u32p, ctypes.c_uint32,
            i32p)

    def _function(self, name, *argtypes):
        address = self.egl.eglGetProcAddress(name.encode())
        if not address:
            raise CompilerUnavailableError(f"eglGetProcAddress found no {name}")
        return ctypes.CFUNCTYPE(None, *argtypes)(address)

    def _current_state(self):
        e = self.egl
        return (e.eglGetCurrentDisplay(), e.eglGetCurrentSurface(EGL_DRAW),
                e.eglGetCurrentSurface(EGL_READ), e.eglGetCurrentContext())

    def _make_current(self, state):
        if state[0]:  # with no display nothing was current, and nothing needs undoing
            self.egl.eglMakeCurrent(*state)

    @contextlib.contextmanager
    def current(self):
        previous = self._current_state()
        self._make_current(self.state)
        try:
            assert self.ctx.error == "GL_NO_ERROR"
            yield self.ctx
            assert self.ctx.error == "GL_NO_ERROR"
        finally:
            self._make_current(previous)

    def release(self):
        previous = self._current_state()
        self._make_current(self.state)
        self.ctx.release()
        if previous[3] != self.state[3]:
            self._make_current(previous)

    def member_layout(self, program, block: UniformBlock) -> list[tuple]:
        """(name, offset, array stride, matrix stride, array length) per member, from GL."""
        names = [f"{block.name}.{f.name}" + ("[0]" if f.array is not None else "")
                 for f in block.fields]
        count = len(names)
        indices = (ctypes.c_uint32 * count)()
        self.get_uniform_indices(program.glo, count,
                                 (ctypes.c_char_p * count)(*(n.encode() for n in names)),
                                 indices)
        missing = [n for n, i in zip(names, indices) if i == GL_INVALID_INDEX]
        assert not missing, f"driver reports no active member {missing}"

        def query(pname):
            out = (ctypes.c_int32 * count)()
            self.get_active_uniformsiv(program.glo, count, indices, pname, out)
            return list(out)

        offsets, strides = query(GL_UNIFORM_OFFSET), query(GL_UNIFORM_ARRAY_STRIDE)
        matrix_strides, lengths = query(GL_UNIFORM_MATRIX_STRIDE), query(GL_UNIFORM_SIZE)
        assert len(set(query(GL_UNIFORM_BLOCK_INDEX))) == 1
        return [(f.name, offsets[i], strides[i], matrix_strides[i], lengths[i])
                for i, f in enumerate(block.fields)]


@pytest.fixture(scope="module")
def driver():
    try:
        gl = DriverGL()
    except (CompilerUnavailableError, OSError) as err:
        _unavailable(f"no GL context for the std140 driver tests: {err}")
    yield gl
    gl.release()


def _ours(block: UniformBlock) -> list[tuple]:
    return [(f.name, m.offset, m.stride, f.matrix_stride, f.count)
            for f, m in zip(block.fields, block.layout())]


def _program(ctx, blocks):
    return ctx.program(vertex_shader="#version 330\nvoid main() { gl_Position = vec4(0.0); }\n",
                       fragment_shader=_fragment("330", blocks))


def _assert_driver_agrees(driver, ctx, block):
    program = _program(ctx, [block])
    try:
        assert program[block.name].size == block.size
        assert driver.member_layout(program, block) == _ours(block)
    finally:
        program.release()


@pytest.mark.gl
@pytest.mark.parametrize("block", TERRAIN_BLOCKS, ids=lambda b: b.name)
def test_driver_reports_our_size_and_offsets(driver, block):
    with driver.current() as ctx:
        _assert_driver_agrees(driver, ctx, block)


@pytest.mark.gl
@pytest.mark.parametrize("array", [None, 3])
def test_driver_agrees_on_every_type_between_scalars(driver, array):
    # Deterministic cover of alignment (float before) and trailing padding (float after).
    specs = [spec for t in sorted(TYPES) for spec in (("float", None), (t, array))]
    with driver.current() as ctx:
        _assert_driver_agrees(driver, ctx, _block(*specs, ("float", None)))


@pytest.mark.gl
@settings(max_examples=40, derandomize=True, database=None, deadline=None)
@given(specs=_SPECS)
def test_driver_agrees_on_random_blocks(driver, specs):
    with driver.current() as ctx:
        _assert_driver_agrees(driver, ctx, _block(*specs))


_READBACK_FRAGMENT = """
layout(location = 0) out vec4 values;
layout(location = 1) out uvec4 flags;
void main() {
    int x = int(gl_FragCoord.x);
    if (x == 0) values = conf.sun_light;
    else if (x == 1) values = vec4(camera.viewport_size, camera.proj[2][3], camera.proj[3][2]);
    else values = vec4(shadow.cascade_planes[3], shadow.shadowmap_size,
                       shadow.light_space_view_proj_matrix[2][3][0]);
    flags = uvec4(conf.ssao_kernel, conf.normal_mode, conf.overlay_shadowmaps_enabled,
                  conf.ssao_blur_kernel_size);
}
"""
_FULLSCREEN_VERTEX = """#version 330
void main() {
    gl_Position = vec4(float((gl_VertexID & 1) * 4 - 1), float((gl_VertexID >> 1) * 4 - 1), 0, 1);
}
"""


@pytest.mark.gl
def test_render_reads_back_one_field_per_block(driver):
    import moderngl

    proj = np.eye(4)
    proj[3, 2], proj[2, 3] = -1.0, 7.5   # maths notation: GLSL proj[2][3] is row 3, column 2
    lights = np.stack([np.eye(4)] * 4)
    lights[2, 0, 3] = 42.0               # GLSL [2][3][0]: cascade 2, column 3, row 0
    values = {
        SHARED_CONFIG: {"sun_light": (0.25, 0.5, 0.75, 2.0), "ssao_kernel": 17,
                        "overlay_shadowmaps_enabled": 1},
        CAMERA_CONFIG: {"viewport_size": (640, 480), "proj": proj},
        SHADOW_CONFIG: {"cascade_planes": (1, 10, 100, 1000, 10000),
                        "shadowmap_size": (2048, 1024), "light_space_view_proj_matrix": lights},
    }
    headers = "".join((DEFAULT_HEADER_DIR / header_filename(b)).read_text(encoding="utf-8")
                      for b in TERRAIN_BLOCKS)
    with driver.current() as ctx:
        program = ctx.program(vertex_shader=_FULLSCREEN_VERTEX,
                              fragment_shader="#version 330\n" + headers + _READBACK_FRAGMENT)
        buffers = []
        for block, block_values in values.items():
            program[block.name].binding = block.binding
            buffers.append(ctx.buffer(block.pack(block_values)))
            buffers[-1].bind_to_uniform_block(block.binding)
        targets = [ctx.texture((3, 1), 4, dtype="f4"), ctx.texture((3, 1), 4, dtype="u4")]
        fbo = ctx.framebuffer(color_attachments=targets)
        vao = ctx.vertex_array(program, [])
        fbo.use()
        vao.render(moderngl.TRIANGLES, vertices=3)
        floats = np.frombuffer(fbo.read(components=4, dtype="f4", attachment=0), "<f4")
        uints = np.frombuffer(fbo.read(components=4, dtype="u4", attachment=1), "<u4")
        for obj in [vao, fbo, *targets, *buffers, program]:
            obj.release()
    assert floats.reshape(3, 4).tolist() == [[0.25, 0.5, 0.75, 2.0], [640, 480, -1.0, 7.5],
                                             [1000, 2048, 1024, 42.0]]
    assert uints.reshape(3, 4).tolist() == [[17, 1, 1, 1]] * 3
