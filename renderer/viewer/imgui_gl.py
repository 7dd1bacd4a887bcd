"""imgui's draw data drawn with moderngl on the viewer's own context (no PyOpenGL, no
moderngl-window window classes): one program, imgui's textures (the font atlas) as moderngl
textures, one vertex / index buffer pair refilled per command list, a scissor per command.

imgui 1.92's texture protocol (``BackendFlags_.renderer_has_textures``): imgui lists the textures
it wants created, updated or destroyed in ``platform_io.textures``; ``update_textures`` serves
them and hands imgui the GL name as the texture id, which the draw commands name again.
"""

from __future__ import annotations

import ctypes

import moderngl
import numpy as np
from imgui_bundle import imgui

_VS = """#version 330
uniform mat4 projection;
in vec2 position;
in vec2 uv;
in vec4 colour;
out vec2 v_uv;
out vec4 v_colour;
void main() {
    v_uv = uv;
    v_colour = colour;
    gl_Position = projection * vec4(position, 0.0, 1.0);
}
"""
_FS = """#version 330
uniform sampler2D atlas;
in vec2 v_uv;
in vec4 v_colour;
out vec4 out_colour;
void main() { out_colour = v_colour * texture(atlas, v_uv); }
"""


class ImguiRenderer:
    """Draws ``imgui.get_draw_data()`` onto whatever framebuffer is bound (the window)."""

    def __init__(self, ctx: moderngl.Context):
        assert imgui.VERTEX_SIZE == 20 and imgui.INDEX_SIZE in (2, 4), "ImDrawVert: pos, uv, rgba8"
        self.ctx = ctx
        self.program = ctx.program(vertex_shader=_VS, fragment_shader=_FS)
        self.vbo = ctx.buffer(reserve=1 << 16, dynamic=True)
        self.ibo = ctx.buffer(reserve=1 << 16, dynamic=True)
        self.vao = ctx.vertex_array(self.program, [(self.vbo, "2f 2f 4f1", "position", "uv", "colour")],
                                    index_buffer=self.ibo, index_element_size=imgui.INDEX_SIZE)
        self.textures: dict[int, moderngl.Texture] = {}
        io = imgui.get_io()
        io.backend_flags |= imgui.BackendFlags_.renderer_has_textures
        limit = ctx.info["GL_MAX_TEXTURE_SIZE"]
        imgui.get_platform_io().renderer_texture_max_width = limit
        imgui.get_platform_io().renderer_texture_max_height = limit

    # -- textures --------------------------------------------------------------------------------
    def update_textures(self) -> None:
        for tex in imgui.get_platform_io().textures:
            if tex.status != imgui.ImTextureStatus.ok:
                self._update(tex)

    def _update(self, tex) -> None:
        status = tex.status
        if status == imgui.ImTextureStatus.want_create:
            assert tex.format == imgui.ImTextureFormat.rgba32
            texture = self.ctx.texture((tex.width, tex.height), 4, tex.get_pixels_array().tobytes())
            texture.filter = (moderngl.LINEAR, moderngl.LINEAR)   # imgui's baked lines want bilinear
            texture.repeat_x = texture.repeat_y = False
            self.textures[texture.glo] = texture
            tex.set_tex_id(texture.glo)
            tex.status = imgui.ImTextureStatus.ok
        elif status == imgui.ImTextureStatus.want_updates:
            texture = self.textures[tex.tex_id]
            pixels = tex.get_pixels_array().reshape(tex.height, tex.width, 4)
            for r in tex.updates:   # only regions never used before: no frame reads them yet
                block = np.ascontiguousarray(pixels[r.y:r.y + r.h, r.x:r.x + r.w])
                texture.write(block.tobytes(), viewport=(r.x, r.y, r.w, r.h))
            tex.status = imgui.ImTextureStatus.ok
        elif status == imgui.ImTextureStatus.want_destroy:
            texture = self.textures.pop(tex.tex_id, None)
            if texture is not None:
                texture.release()
            tex.set_tex_id(0)
            tex.status = imgui.ImTextureStatus.destroyed

    # -- drawing ---------------------------------------------------------------------------------
    def render(self, draw_data, framebuffer_size: tuple[int, int]) -> None:
        """Blend ``draw_data`` over the bound framebuffer; leaves blending and scissor off (the
        pipeline's passes expect them off)."""
        ctx = self.ctx
        fw, fh = framebuffer_size
        (x0, y0), (dw, dh) = draw_data.display_pos, draw_data.display_size
        if dw <= 0 or dh <= 0:
            return
        sx, sy = fw / dw, fh / dh   # framebuffer pixels per imgui unit
        projection = np.array([[2.0 / dw, 0, 0, 0], [0, -2.0 / dh, 0, 0], [0, 0, -1.0, 0],
                               [-(2 * x0 + dw) / dw, (2 * y0 + dh) / dh, 0, 1]], dtype="f4")
        self.program["projection"].write(projection.tobytes())
        self.program["atlas"].value = 0
        ctx.viewport = (0, 0, fw, fh)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = (moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA,
                          moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA)
        try:
            for commands in draw_data.cmd_lists:
                self._fill(self.vbo, commands.vtx_buffer, imgui.VERTEX_SIZE)
                self._fill(self.ibo, commands.idx_buffer, imgui.INDEX_SIZE)
                for command in commands.cmd_buffer:
                    cx0, cy0, cx1, cy1 = command.clip_rect
                    left, top = int((cx0 - x0) * sx), int((cy0 - y0) * sy)
                    right, bottom = int((cx1 - x0) * sx), int((cy1 - y0) * sy)
                    if right <= left or bottom <= top:
                        continue
                    ctx.scissor = (left, fh - bottom, right - left, bottom - top)   # GL: y up
                    self.textures[command.tex_ref.get_tex_id()].use(0)
                    self.vao.render(moderngl.TRIANGLES, vertices=command.elem_count,
                                    first=command.idx_offset)
        finally:
            ctx.scissor = None
            ctx.disable(moderngl.BLEND)

    @staticmethod
    def _fill(buffer: moderngl.Buffer, vector, item_size: int) -> None:
        size = vector.size() * item_size
        if size > buffer.size:
            buffer.orphan(max(size, buffer.size * 2))
        buffer.write(ctypes.string_at(vector.data_address(), size))

    def release(self) -> None:
        for tex in imgui.get_platform_io().textures:   # imgui forgets them: the context goes too
            if tex.status != imgui.ImTextureStatus.destroyed:
                tex.set_tex_id(0)
                tex.status = imgui.ImTextureStatus.destroyed
        for texture in self.textures.values():
            texture.release()
        self.textures.clear()
        for obj in (self.vao, self.vbo, self.ibo, self.program):
            obj.release()
